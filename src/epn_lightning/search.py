"""What a hyperparameter search may optimise: a validation metric (`optimized_metric`), checked at
the door, so that no sweeper ever selects settings by a test metric."""

import sys
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from epn_lightning.errors import USAGE_EXIT_STATUS, ConfigValueError, UserError, format_error

VALIDATION_PREFIX = "val/"
"""The prefix of every validation metric the models log (val/ade_5s, val/rmse_5s, val/loss, ...)."""


def check_objective(name: object, sweeper_target: str) -> None:
    """`name` (optimized_metric) is a validation metric or null; a sweeper that minimises the
    returned value (Optuna) needs one."""
    if name is not None and not str(name).startswith(VALIDATION_PREFIX):
        raise ConfigValueError(
            "optimized_metric", "a validation metric, e.g. val/ade_5s (never a test metric)", name
        )
    if name is None and "optuna" in sweeper_target.lower():
        raise ConfigValueError(
            "optimized_metric",
            "the validation metric the Optuna sweep minimises, e.g. val/ade_5s",
            name,
            hint="use hparams_search=optuna, which sets it",
        )


class SearchObjectiveCallback(Callback):
    """Refuses a multirun whose objective is not a validation metric before any job starts:
    `<prog>: error: ...` and exit status 2."""

    def __init__(self, prog: str = "epn-train") -> None:
        self.prog = prog

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        sweeper = str(OmegaConf.select(config, "hydra.sweeper._target_", default="") or "")
        try:
            check_objective(OmegaConf.select(config, "optimized_metric", default=None), sweeper)
        except UserError as error:
            # Hydra turns a callback's exception into a warning and goes on: exit here instead
            print(format_error(self.prog, error), file=sys.stderr, flush=True)
            raise SystemExit(USAGE_EXIT_STATUS) from None
