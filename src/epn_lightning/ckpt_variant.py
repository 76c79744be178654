"""`${epn_ckpt_variant:}`: the model variant stored in the checkpoint `ckpt_path` names, so that
epn-eval and epn-predict runs land in `outputs/<task>/<data>/<variant>/<date_time>_<pid>` as
training runs do.

Hydra resolves it when it makes the run directory, never for `--help`; only then is the
checkpoint read (with torch, weights_only). A checkpoint that cannot be read here gives
`from_checkpoint`: the command itself then refuses it in one line.
"""

from __future__ import annotations

import functools
import os
import re
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from epn_lightning.runs import last_checkpoint

RESOLVER = "epn_ckpt_variant"
FALLBACK = "from_checkpoint"
"""The directory name when the checkpoint is missing, unreadable or names no usable variant."""
_DIRECTORY_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}")


def run_directories() -> list[Path]:
    """Where `ckpt_path=last` looks, as epn-eval does: the launch directory (Hydra's
    `runtime.cwd`, else the current one), then the run directory once Hydra has chosen it."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return [Path(os.getcwd())]
    runtime = HydraConfig.get().runtime
    chosen = OmegaConf.select(runtime, "output_dir", default=None)
    return [Path(str(runtime.cwd)), *([Path(str(chosen))] if chosen else [])]


def checkpoint_file(ckpt_path: str) -> Path:
    """The file `ckpt_path` names: `last` is the first existing `checkpoints/last.ckpt` of
    `run_directories()` (the launch directory's while Hydra is still naming the run directory)."""
    if ckpt_path != "last":
        return Path(ckpt_path)
    candidates = [last_checkpoint(directory) for directory in run_directories()]
    return next((path for path in candidates if path.is_file()), candidates[0])


@functools.lru_cache(maxsize=8)
def stored_variant(path: str, stamp: tuple[int, int]) -> str:
    """The variant in the hyper-parameters of checkpoint `path`, a safe directory name, else
    FALLBACK. `stamp` (mtime, size) keys the cache, so a rewritten file is read again."""
    from epn_lightning.checkpoints import read_hyperparameters

    variant = str(read_hyperparameters(Path(path)).get("variant", ""))
    return variant if _DIRECTORY_NAME.fullmatch(variant) else FALLBACK


def checkpoint_variant(*, _root_: DictConfig) -> str:
    """The resolver: the variant of the config's `ckpt_path`, or FALLBACK when there is none yet
    (`???`, null) or it cannot be read. Any failure falls back, because naming the run directory
    is not where a bad checkpoint is reported."""
    if OmegaConf.is_missing(_root_, "ckpt_path") or _root_.get("ckpt_path") is None:
        return FALLBACK
    try:
        path = checkpoint_file(str(_root_.ckpt_path)).resolve()
        info = path.stat()
        return stored_variant(str(path), (info.st_mtime_ns, info.st_size))
    except Exception:
        return FALLBACK


def register_resolver() -> None:
    """Register `${epn_ckpt_variant:}` (idempotent)."""
    OmegaConf.register_new_resolver(RESOLVER, checkpoint_variant, replace=True)
