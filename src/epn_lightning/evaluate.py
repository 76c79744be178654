"""`epn-eval ckpt_path=PATH`: evaluate a checkpoint on the test split (Hydra app)."""

import logging
from pathlib import Path

import hydra
import lightning.pytorch as pl
from hydra.utils import instantiate
from omegaconf import DictConfig

from epn_lightning.callbacks import BatchSeed
from epn_lightning.checkpoints import load_module
from epn_lightning.evaluation import evaluate_on_test
from epn_lightning.hydra_app import CONFIG_DIR, build_loggers, finish_wandb

log = logging.getLogger(__name__)


def data_shape(cfg: DictConfig) -> dict[str, float | int]:
    pre = cfg.data.preprocess
    return {
        "history_steps": int(pre.history_steps),
        "future_steps": int(pre.future_steps),
        "sample_rate_hz": float(pre.sample_rate_hz),
        "grid_rows": int(pre.grid.rows),
        "grid_cols": int(pre.grid.cols),
    }


@hydra.main(config_path=CONFIG_DIR, config_name="eval", version_base="1.3")
def main(cfg: DictConfig) -> float | None:
    pl.seed_everything(int(cfg.seed), workers=True)
    model = load_module(Path(cfg.ckpt_path), data_shape(cfg), cfg.get("expect_variant"))
    model.set_sampling(**cfg.get("sampling", {}))
    datamodule = instantiate(cfg.data)
    callbacks = [BatchSeed(int(cfg.seed))]  # the same k latent samples on every evaluation
    trainer: pl.Trainer = instantiate(cfg.trainer, logger=build_loggers(cfg), callbacks=callbacks)
    try:
        payload = evaluate_on_test(
            trainer, model, datamodule, Path(cfg.paths.output_dir), str(cfg.data.name), plan=str(cfg.plan)
        )
    finally:
        finish_wandb()
    log.info("%s", payload)
    return payload["rmse"]["5s"]


if __name__ == "__main__":
    main()
