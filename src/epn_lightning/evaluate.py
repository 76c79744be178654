"""`epn-eval ckpt_path=PATH|last`: evaluate a checkpoint on the test split (Hydra app).

`ckpt_path=last` is `checkpoints/last.ckpt` of the directory the command starts in (a run
directory), else of the Hydra run directory. A checkpoint trained with other sample settings
(horizons, rate, grid, kinematics) is refused; another dataset, root or split is evaluated, with
a warning, and `trained_on` / `evaluated_on` in metrics.json say what each was. The run
directory is `outputs/eval/<data>/<variant>/<date_time>_<pid>`, the variant read from the
checkpoint (`model.variant` in conf/eval.yaml); `debug=fast` runs go under `outputs/debug/`.

Lightning, torch and wandb are imported inside `main`, after Hydra has composed the config, so
`--help` answers without them.
"""

import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from epn_lightning.ckpt_variant import register_resolver
from epn_lightning.errors import ConfigValueError, reports_user_errors
from epn_lightning.hydra_app import CONFIG_DIR, fast_help, finish_wandb
from epn_lightning.quiet import lightning_logs_once, setup_console
from epn_lightning.schemas import validate_config

if TYPE_CHECKING:
    from epn_lightning.models.module import TrajectoryModule

register_resolver()  # ${epn_ckpt_variant:}: the run directory is named by the checkpoint's variant


class OtherDataWarning(UserWarning):
    """The evaluation data differ from the checkpoint's training data (evaluated anyway)."""


def data_shape(cfg: DictConfig) -> dict[str, float | int]:
    pre = cfg.data.preprocess
    return {
        "history_steps": int(pre.history_steps),
        "future_steps": int(pre.future_steps),
        "sample_rate_hz": float(pre.sample_rate_hz),
        "grid_rows": int(pre.grid.rows),
        "grid_cols": int(pre.grid.cols),
    }


def announce(lines: list[str]) -> None:
    """One `epn-eval: warning:` line each (quiet.setup_console): the evaluation data differ from
    training."""
    for line in lines:
        warnings.warn(f"evaluating on other data than trained on: {line}", OtherDataWarning, stacklevel=2)


def apply_compile_setting(model: "TrajectoryModule", cfg: DictConfig) -> None:
    """`model.compile` of conf/eval.yaml: true / false sets the checkpoint's model.compile for
    this evaluation (`TrajectoryModule.set_compiled`), null keeps it as trained."""
    setting = cfg.model.get("compile")
    if setting is None:
        return
    if not isinstance(setting, bool):
        raise ConfigValueError("model.compile", "true, false or null", setting)
    model.set_compiled(setting)


@fast_help
@hydra.main(config_path=CONFIG_DIR, config_name="eval", version_base="1.3")
@reports_user_errors("epn-eval")
def main(cfg: DictConfig) -> None:
    """Evaluate `cfg.ckpt_path` on the test split. Returns nothing: a sweeper over epn-eval must
    not select settings by a test metric."""
    setup_console("epn-eval")
    validate_config(cfg)
    import lightning.pytorch as pl

    lightning_logs_once()

    from epn_lightning.callbacks import BatchSeed
    from epn_lightning.checkpoints import (
        CheckpointMismatchError,
        check_compatible,
        compare_data,
        data_identity,
        hyperparameters,
        load_module,
        read_checkpoint,
        resolve_checkpoint,
    )
    from epn_lightning.counterfactual_eval import counterfactual_manifest
    from epn_lightning.hydra_app import build_callbacks, build_loggers, build_trainer, instantiate_config
    from epn_lightning.testpass import evaluate_on_test

    pl.seed_everything(int(cfg.seed), workers=True)
    output_dir = Path(cfg.paths.output_dir)
    path = resolve_checkpoint(str(cfg.ckpt_path), [Path(HydraConfig.get().runtime.cwd), output_dir])
    checkpoint = read_checkpoint(path)
    check_compatible(path, hyperparameters(path, checkpoint), data_shape(cfg), cfg.get("expect_variant"))
    datamodule = instantiate_config(cfg.data, "data")
    counterfactual_manifest(datamodule)  # a bad counterfactual manifest is refused before any work
    evaluated_on = datamodule.data_identity()
    trained_on = data_identity(checkpoint)
    if trained_on is None:
        announce([f"{path} does not record its training data (written before epn-lightning stored it)"])
    else:
        refusals, notes = compare_data(trained_on, evaluated_on)
        if refusals:
            raise CheckpointMismatchError(
                path,
                "a checkpoint trained with the data config's sample settings",
                found="; ".join(refusals),
                hint="set these data.preprocess values as in training (its .hydra/config.yaml)",
            )
        announce(notes)
    datamodule.check_splits(["test"])
    model = load_module(path)
    apply_compile_setting(model, cfg)
    try:
        model.set_sampling(**cfg.get("sampling", {}))
    except ConfigValueError:  # a value out of range names its own key (sampling.k, ...)
        raise
    except ValueError as error:
        raise ConfigValueError(
            "sampling", f"sampling settings {model.variant!r} accepts", str(error)
        ) from error
    # the same k latent samples on every evaluation; conf/eval.yaml's callbacks: epn-train's progress bar
    callbacks = [BatchSeed(int(cfg.seed)), *build_callbacks(cfg)]
    trainer = build_trainer(cfg, build_loggers(cfg), callbacks)
    provenance = {"trained_on": trained_on, "evaluated_on": evaluated_on}
    try:
        evaluate_on_test(  # logs the RMSE and ADE/FDE tables (testpass.metrics_tables)
            trainer,
            model,
            datamodule,
            output_dir,
            str(cfg.data.name),
            provenance=provenance,
        )
    finally:
        finish_wandb()


if __name__ == "__main__":
    main()
