"""The model.net settings an experiment config sets, read from its file, for the tests that build
a model directly (one source: the YAML)."""

from importlib.resources import files
from typing import Any

from omegaconf import OmegaConf


def experiment_net(name: str) -> dict[str, Any]:
    """model.net of conf/experiment/<name>.yaml as a plain dict."""
    config = OmegaConf.load(str(files("epn_lightning") / "conf" / "experiment" / f"{name}.yaml"))
    return dict(OmegaConf.to_container(config.model.net))


LEARNT_GAIN: dict[str, Any] = experiment_net("learnt_gain")
"""The default before rule Q (experiment=learnt_gain): the learnt plan gain on the reaction's and
the deviation's delayed signals, no reaction at gain 1, the prior as the reaction's free path."""
