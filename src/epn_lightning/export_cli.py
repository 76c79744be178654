"""`epn-export ckpt_path=CKPT out=FILE.pt2 [plans=16]` (Hydra app): write the torch.export program
of a checkpoint's tensor-level prediction (export.py). torch is imported after Hydra has composed
the config, so `--help` answers without it."""

from pathlib import Path

import hydra
from omegaconf import DictConfig

from epn_lightning.errors import ConfigValueError, reports_user_errors
from epn_lightning.hydra_app import CONFIG_DIR, fast_help
from epn_lightning.quiet import setup_console


def check_plans(plans: object) -> int:
    """`plans`: the example's number of candidate plans, an integer >= 1."""
    if isinstance(plans, bool) or not isinstance(plans, int) or plans < 1:
        raise ConfigValueError("plans", "an integer >= 1 (candidate plans of the traced example)", plans)
    return plans


@fast_help
@hydra.main(config_path=CONFIG_DIR, config_name="export", version_base="1.3")
@reports_user_errors("epn-export")
def main(cfg: DictConfig) -> None:
    setup_console("epn-export")
    plans = check_plans(cfg.plans)
    from epn_lightning.export import write_program

    out = write_program(Path(str(cfg.ckpt_path)), Path(str(cfg.out)), plans)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
