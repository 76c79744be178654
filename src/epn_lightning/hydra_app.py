"""Shared plumbing of the Hydra entry points: where conf/ is, and building objects from config.

Importing it registers the resolvers and schemas the configs use; it imports no torch, Lightning
or wandb (the console scripts' `--help` stays fast).
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from epn_lightning.conf_path import CONFIG_DIR as CONFIG_DIR
from epn_lightning.errors import ConfigValueError, UserError
from epn_lightning.run_claim import run_id
from epn_lightning.runs import LAST_CHECKPOINT, checkpoint_dir, in_multirun
from epn_lightning.schemas import register_schemas

if TYPE_CHECKING:
    import lightning.pytorch as pl


HELP_FLAGS: tuple[str, ...] = ("--help", "-h")
"""Hydra's flags for the application's help."""


@contextlib.contextmanager
def shared_group_listing() -> Iterator[None]:
    """Within it, Hydra's listings of config-group options (what `--help` prints) share one config
    repository. Hydra 1.3 builds, and deep-copies, its whole repository for each listing: about
    100 copies for these configs, most of `--help`'s time. A listing takes no overrides and changes
    nothing in the repository, so one copy gives every listing the same answer; composing a config
    (with overrides) still builds its own."""
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    build = ConfigLoaderImpl._parse_overrides_and_create_caching_repo
    shared: dict[int, Any] = {}

    def listing_repository(loader: ConfigLoaderImpl, config_name: str | None, overrides: list[str]) -> Any:
        if config_name is not None or overrides:
            return build(loader, config_name, overrides)
        if id(loader) not in shared:
            shared[id(loader)] = build(loader, config_name, overrides)
        return shared[id(loader)]

    ConfigLoaderImpl._parse_overrides_and_create_caching_repo = listing_repository  # type: ignore[method-assign]
    try:
        yield
    finally:
        ConfigLoaderImpl._parse_overrides_and_create_caching_repo = build  # type: ignore[method-assign]


def fast_help(app: Callable[..., Any]) -> Callable[..., Any]:
    """A Hydra app (the `hydra.main` function) whose `--help` lists the config groups from one
    repository (`shared_group_listing`): the same text, faster. Every other call is the app's."""

    @functools.wraps(app)
    def run(*args: Any, **kwargs: Any) -> Any:
        if not any(flag in sys.argv[1:] for flag in HELP_FLAGS):
            return app(*args, **kwargs)
        with shared_group_listing():
            return app(*args, **kwargs)

    return run


def cpu_default_precision() -> str:
    """`bf16-mixed` on CPUs with native bfloat16 matrix units (AMX tiles and AVX-512 BF16),
    `32-true` elsewhere: the CPU trainer's default `precision` (docs/results.md, "Speed")."""
    import torch

    native = torch.cpu._is_amx_tile_supported() and torch.cpu._is_avx512_bf16_supported()
    return "bf16-mixed" if native else "32-true"


def launch_dir() -> str:
    """Hydra's `runtime.cwd` inside a job; before Hydra has set its config, the current directory.
    `paths.root_dir` reads it: Hydra 1.3's sweeper resolves `hydra.sweep.dir` (under
    `paths.log_dir`) before it sets the config that `${hydra:runtime.cwd}` reads."""
    if HydraConfig.initialized():
        return str(HydraConfig.get().runtime.cwd)
    return os.getcwd()


OmegaConf.register_new_resolver("epn_cpu_precision", cpu_default_precision, replace=True)
OmegaConf.register_new_resolver("epn_launch_dir", launch_dir, replace=True)
OmegaConf.register_new_resolver("epn_run_id", run_id, use_cache=True, replace=True)
register_schemas()


CSV_LOGGER_TARGET = "epn_lightning.loggers.CSVLogger"


def sweep_name() -> str | None:
    """The sweep directory's name in a multirun (used as the wandb group)."""
    if not in_multirun():
        return None
    return Path(HydraConfig.get().sweep.dir).name


def build_loggers(cfg: DictConfig, resuming: bool = False) -> list[pl.loggers.Logger]:
    """Instantiate every entry of `cfg.logger`, filling wandb's group, tags and run id. When
    `resuming`, the CSV logger continues the directory's metrics.csv and wandb the run named in
    `<run dir>/wandb_run_id`; otherwise both start new ones (loggers.wandb_run_id)."""
    loggers: list[pl.loggers.Logger] = []
    for name, logger_cfg in (cfg.get("logger") or {}).items():
        overrides: dict[str, Any] = {}
        if logger_cfg.get("_target_") == CSV_LOGGER_TARGET:
            overrides["continue_existing"] = resuming
        if name == "wandb":
            from epn_lightning.loggers import wandb_run_id

            variant, dataset = str(cfg.model.variant), str(cfg.data.name)
            if logger_cfg.get("group") is None:
                overrides["group"] = sweep_name() or f"{dataset}-single"
            if logger_cfg.get("tags") is None:
                overrides["tags"] = [dataset, variant, *[str(t) for t in cfg.get("tags", [])]]
            save_dir = Path(str(logger_cfg.save_dir))
            save_dir.mkdir(parents=True, exist_ok=True)
            run_dir, requested = Path(str(cfg.paths.output_dir)), logger_cfg.get("id")
            requested_id = None if requested is None else str(requested)
            overrides["id"] = wandb_run_id(run_dir, save_dir, resuming, requested_id)
            overrides["resume"] = "allow"
        loggers.append(instantiate(logger_cfg, **overrides))
    return loggers


def instantiate_config(node: DictConfig, key: str, **kwargs: Any) -> Any:
    """`instantiate(node)`, with errors of the config values unwrapped from Hydra's
    InstantiationException: a UserError as itself, a ValueError / TypeError of the constructor
    as a ConfigValueError naming `key` (e.g. `model`, `data`)."""
    try:
        return instantiate(node, **kwargs)
    except InstantiationException as error:
        cause = error.__cause__
        if isinstance(cause, UserError):
            raise cause from None
        if isinstance(cause, (ValueError, TypeError)):
            target = node.get("_target_", "?")
            raise ConfigValueError(key, f"settings {target} accepts", str(cause)) from error
        raise


STEP_CHECKPOINT_KEY = "checkpoint_every_n_steps"
"""`trainer.checkpoint_every_n_steps=N`: also rewrite checkpoints/last.ckpt every N training steps."""


def build_trainer(
    cfg: DictConfig, loggers: list[pl.loggers.Logger], callbacks: list[pl.Callback]
) -> pl.Trainer:
    """The Lightning Trainer of `cfg.trainer`, with a mid-epoch last.ckpt writer when
    `trainer.checkpoint_every_n_steps` is set (a positive integer; null = epoch ends only)."""
    trainer_cfg = OmegaConf.to_container(cfg.trainer, resolve=True)
    assert isinstance(trainer_cfg, dict)
    every = trainer_cfg.pop(STEP_CHECKPOINT_KEY, None)
    if every is not None:
        from epn_lightning.callbacks import RunCheckpoint

        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ConfigValueError(f"trainer.{STEP_CHECKPOINT_KEY}", "a positive integer or null", every)
        step_checkpoint = RunCheckpoint(
            dirpath=checkpoint_dir(str(cfg.paths.output_dir)),
            filename=Path(LAST_CHECKPOINT).stem,
            monitor=None,
            save_top_k=1,
            every_n_train_steps=every,
            enable_version_counter=False,
        )
        callbacks = [*callbacks, step_checkpoint]
    return instantiate_config(OmegaConf.create(trainer_cfg), "trainer", logger=loggers, callbacks=callbacks)


def build_callbacks(cfg: DictConfig) -> list[pl.Callback]:
    return [instantiate(c) for c in (cfg.get("callbacks") or {}).values()]


def resolved_config(cfg: DictConfig) -> dict[str, Any]:
    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    return container


def finish_wandb() -> None:
    """Close the wandb run of this job (each multirun job must get its own run); nothing to do
    when this process never imported wandb."""
    wandb = sys.modules.get("wandb")
    if wandb is not None and wandb.run is not None:
        wandb.finish()
