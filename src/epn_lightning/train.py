"""`epn-train`: train one model of the EPN family, test it, write metrics.json (Hydra app).

epn-train data=highd model=epn
epn-train --multirun experiment=ablation data=ngsim
"""

import logging
import traceback
from pathlib import Path
from typing import Any

import hydra
import lightning.pytorch as pl
from hydra.utils import instantiate
from omegaconf import DictConfig

from epn_lightning.evaluation import evaluate_on_test
from epn_lightning.hydra_app import (
    CONFIG_DIR,
    build_callbacks,
    build_loggers,
    finish_wandb,
    resolved_config,
)
from epn_lightning.report.cli import ERROR_FILE

log = logging.getLogger(__name__)


def resume_path(ckpt_path: str | None, output_dir: Path) -> str | None:
    """`last` means this run directory's checkpoints/last.ckpt; anything else is a path."""
    if ckpt_path is None:
        return None
    if ckpt_path == "last":
        last = output_dir / "checkpoints" / "last.ckpt"
        if not last.exists():
            raise FileNotFoundError(
                f"ckpt_path=last: no {last}. Resume inside the interrupted run's directory with "
                "hydra.run.dir=<that run dir> ckpt_path=last, or pass ckpt_path=<path to a .ckpt>."
            )
        return str(last)
    if not Path(ckpt_path).exists():
        raise FileNotFoundError(f"ckpt_path={ckpt_path}: no such checkpoint file")
    return ckpt_path


def has_trainable_parameters(model: pl.LightningModule) -> bool:
    return any(p.requires_grad for p in model.parameters())


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (unless the model has no parameters), then test; returns the metrics.json payload."""
    output_dir = Path(cfg.paths.output_dir)
    pl.seed_everything(int(cfg.seed), workers=True)
    datamodule = instantiate(cfg.data)
    model = instantiate(cfg.model)
    loggers = build_loggers(cfg, resuming=cfg.ckpt_path is not None)
    trainer: pl.Trainer = instantiate(cfg.trainer, logger=loggers, callbacks=build_callbacks(cfg))
    for logger in loggers:
        logger.log_hyperparams(resolved_config(cfg))

    test_ckpt: str | None = None
    if has_trainable_parameters(model):
        trainer.fit(model, datamodule=datamodule, ckpt_path=resume_path(cfg.ckpt_path, output_dir))
        best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
        test_ckpt = best or None
    else:
        log.info("%s has no trainable parameters: skipping fit, evaluating directly", cfg.model.variant)
    if not cfg.test_after_fit:
        return {}
    return evaluate_on_test(
        trainer, model, datamodule, output_dir, str(cfg.data.name), ckpt_path=test_ckpt, plan=str(cfg.plan)
    )


@hydra.main(config_path=CONFIG_DIR, config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    """Hydra entry point; returns the test RMSE at 5 s (for sweepers that optimise it)."""
    output_dir = Path(cfg.paths.output_dir)
    (output_dir / ERROR_FILE).unlink(missing_ok=True)  # an earlier attempt's failure no longer applies
    try:
        payload = train(cfg)
    except BaseException:
        output_dir.mkdir(parents=True, exist_ok=True)
        (output_dir / ERROR_FILE).write_text(traceback.format_exc())
        raise
    finally:
        finish_wandb()
    return payload.get("rmse", {}).get("5s")


if __name__ == "__main__":
    main()
