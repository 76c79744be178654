"""`epn-train`: train one model of the EPN family, test it, write metrics.json (Hydra app).

epn-train data=highd model=epn
epn-train --multirun experiment=ablation data=ngsim

Lightning, torch and wandb are imported inside the functions that use them, so `--help` and a
setting refused at the door answer without them.
"""

from __future__ import annotations

import logging
import sys
import traceback
from pathlib import Path
from typing import TYPE_CHECKING, Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from epn_lightning.errors import ConfigValueError, reports_user_errors
from epn_lightning.hydra_app import CONFIG_DIR, fast_help, finish_wandb
from epn_lightning.quiet import lightning_logs_once, setup_console
from epn_lightning.runs import AUTO_CHECKPOINT, checkpoint_dir, clear_error, last_checkpoint, write_error
from epn_lightning.schemas import validate_config
from epn_lightning.search import check_objective

if TYPE_CHECKING:
    import lightning.pytorch as pl

log = logging.getLogger(__name__)


def decided_checkpoint(ckpt_path: str | None, output_dir: Path) -> str | None:
    """`ckpt_path` with `auto` decided: `last` when `output_dir` has checkpoints/last.ckpt,
    else None (a fresh start); any other value as it is."""
    if ckpt_path is None or str(ckpt_path) != AUTO_CHECKPOINT:
        return ckpt_path
    return "last" if last_checkpoint(output_dir).is_file() else None


def read_resume(ckpt_path: str | None, output_dir: Path) -> tuple[Path, dict[str, Any]] | None:
    """The checkpoint to resume and its contents, or None: `last` means this run directory's
    checkpoints/last.ckpt, `auto` the same if it exists (None otherwise); anything else is a
    path. Read with weights_only=True, so a truncated file fails before any work."""
    from epn_lightning.checkpoints import read_checkpoint, resolve_checkpoint

    ckpt_path = decided_checkpoint(ckpt_path, output_dir)
    if ckpt_path is None:
        return None
    path = resolve_checkpoint(str(ckpt_path), [output_dir])
    return path, read_checkpoint(path)


def resume_path(ckpt_path: str | None, output_dir: Path) -> str | None:
    """The path of `read_resume`'s checkpoint, or None."""
    resume = read_resume(ckpt_path, output_dir)
    return None if resume is None else str(resume[0])


def check_resume(
    path: Path,
    checkpoint: dict[str, Any],
    model: pl.LightningModule,
    identity: dict[str, Any],
    allow_other_data: bool,
) -> dict[str, Any] | None:
    """Refuse resuming `checkpoint` into another model or onto other data (checkpoints.
    check_resume_model / check_resume_data); warn about what `allow_other_data` lets through.
    Returns the data the checkpoint was trained on, when they differ from `identity`."""
    from epn_lightning.checkpoints import check_resume_data, check_resume_model, data_identity

    check_resume_model(path, checkpoint, str(getattr(model, "variant", "")), model.state_dict())
    trained = data_identity(checkpoint)
    notes = check_resume_data(path, trained, identity, allow_other_data)
    for line in notes:
        print(f"epn-train: warning: resuming on other data than trained on: {line}", file=sys.stderr)
        log.warning("resuming on other data than trained on: %s", line)
    return trained if trained is not None and notes else None


def test_checkpoint(trainer: pl.Trainer, output_dir: Path) -> str | None:
    """The best checkpoint to test after fit: a file of this run's checkpoints/ directory,
    readable with weights_only=True; None when there is none (test the weights in memory)."""
    from epn_lightning.checkpoints import inside_directory, read_checkpoint

    best = trainer.checkpoint_callback.best_model_path if trainer.checkpoint_callback else ""
    if not best:
        return None
    path = inside_directory(best, checkpoint_dir(output_dir), "the best checkpoint of this run")
    read_checkpoint(path)
    return str(path)


def sweeper_target() -> str:
    """The `_target_` of this job's Hydra sweeper ('' outside Hydra)."""
    return str(HydraConfig.get().sweeper.get("_target_", "")) if HydraConfig.initialized() else ""


def objective_value(trainer: pl.Trainer, name: str) -> float:
    """The value of validation metric `name` that this run returns to a sweeper: the best epoch's
    when `name` is what the best checkpoint monitors (the weights the test pass uses), else the
    last validation epoch's."""
    best = trainer.checkpoint_callback
    if best is not None and getattr(best, "monitor", None) == name and best.best_model_score is not None:
        return float(best.best_model_score)
    if name not in trainer.callback_metrics:
        logged = sorted(k for k in trainer.callback_metrics if k.startswith("val/"))
        raise ConfigValueError(
            "optimized_metric", "a validation metric the model logs: " + ", ".join(logged), name
        )
    return float(trainer.callback_metrics[name])


def train(cfg: DictConfig) -> tuple[dict[str, Any], float | None]:
    """Fit (unless the model has no parameters), then test; returns the metrics.json payload and
    the value of `cfg.optimized_metric` (None when it is null)."""
    import lightning.pytorch as pl

    lightning_logs_once()

    from epn_lightning.counterfactual_eval import counterfactual_manifest
    from epn_lightning.hydra_app import (
        build_callbacks,
        build_loggers,
        build_trainer,
        instantiate_config,
        resolved_config,
    )
    from epn_lightning.testpass import evaluate_on_test

    output_dir = Path(cfg.paths.output_dir)
    pl.seed_everything(int(cfg.seed), workers=True)
    datamodule = instantiate_config(cfg.data, "data")
    model = instantiate_config(cfg.model, "model")
    ckpt_path = decided_checkpoint(cfg.ckpt_path, output_dir)
    if cfg.ckpt_path is not None and str(cfg.ckpt_path) == AUTO_CHECKPOINT:
        last = last_checkpoint(output_dir)
        log.info("ckpt_path=auto: %s", f"resuming from {last}" if ckpt_path else f"no {last}, starting fresh")
    loggers = build_loggers(cfg, resuming=ckpt_path is not None)  # no run starts before log_hyperparams
    trainer = build_trainer(cfg, loggers, build_callbacks(cfg))
    fits = model.trainable  # the rules have no parameters: nothing to fit
    restored = read_resume(ckpt_path, output_dir) if fits else None  # an unreadable one fails first
    resume = None if restored is None else str(restored[0])
    resumed_from = None
    if restored is not None:  # another model or other data are refused before any work
        allow = bool(OmegaConf.select(cfg, "resume.allow_other_data", default=False))
        resumed_from = check_resume(*restored, model, datamodule.data_identity(), allow)
    needed = ["train", "val"] if fits else []
    datamodule.check_splits(needed + (["test"] if cfg.test_after_fit else []))  # before any step
    if cfg.test_after_fit:
        counterfactual_manifest(datamodule)  # a bad counterfactual manifest is refused before fitting
    for logger in loggers:  # after every check: a refused run starts no wandb run
        logger.log_hyperparams(resolved_config(cfg))
    test_ckpt: str | None = None
    if fits:
        trainer.fit(model, datamodule=datamodule, ckpt_path=resume, weights_only=True)
        test_ckpt = test_checkpoint(trainer, output_dir)
    else:
        log.info("%s has no trainable parameters: skipping fit, evaluating directly", cfg.model.variant)
    objective: float | None = None
    if cfg.optimized_metric is not None:
        if not fits:  # no fit, so no validation epoch yet
            trainer.validate(model, datamodule=datamodule, verbose=False)
        objective = objective_value(trainer, str(cfg.optimized_metric))
        log.info("optimized_metric %s = %.6g", cfg.optimized_metric, objective)
    if not cfg.test_after_fit:
        return {}, objective
    identity = datamodule.data_identity()
    provenance = {"trained_on": identity, "evaluated_on": identity}
    if resumed_from is not None:  # resume.allow_other_data: the first part was trained elsewhere
        provenance["resumed_from"] = resumed_from
    payload = evaluate_on_test(
        trainer,
        model,
        datamodule,
        output_dir,
        str(cfg.data.name),
        ckpt_path=test_ckpt,
        provenance=provenance,
    )
    return payload, objective


@fast_help
@hydra.main(config_path=CONFIG_DIR, config_name="train", version_base="1.3")
@reports_user_errors("epn-train")
def main(cfg: DictConfig) -> float | None:
    """Hydra entry point; returns the validation metric `optimized_metric` (for sweepers such as
    Optuna), never a test metric; None when it is null. A failure, a refused setting included,
    is recorded in the run directory's error.txt (runs.write_error)."""
    setup_console("epn-train")
    output_dir = Path(cfg.paths.output_dir)
    clear_error(output_dir)  # an earlier attempt's failure no longer applies
    try:
        validate_config(cfg)
        check_objective(cfg.optimized_metric, sweeper_target())
        _, objective = train(cfg)
    except BaseException:
        write_error(output_dir, traceback.format_exc())  # a refusal's is set aside with its directory
        raise
    finally:
        finish_wandb()
    return objective


if __name__ == "__main__":
    main()
