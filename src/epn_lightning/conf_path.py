"""Where the Hydra configs are: the repository's conf/ (the package is installed editable)."""

from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "conf")
"""Absolute path of the repository's conf/."""


def yaml_defaults(relative: str, *keys: str) -> dict[str, Any]:
    """The values a conf/ YAML file sets (`relative`, e.g. "model/_base.yaml"), at `keys` inside
    it, unresolved: the Python defaults of the classes those values configure read them from
    here, so each default is written once, in the YAML."""
    node: Any = OmegaConf.to_container(OmegaConf.load(Path(CONFIG_DIR) / relative), resolve=False)
    for key in keys:
        node = node[key]
    assert isinstance(node, dict)
    return node
