"""Run and sweep directories that two processes cannot share (epn-train's `RunClaimCallback`).

Before Hydra writes anything into `hydra.run.dir` (or, for a multirun, `hydra.sweep.dir`) the
callback takes an exclusive lock on the directory for the lifetime of the process and refuses,
in one `epn-train: error:` line with exit status 2, a directory that

- another process holds (a concurrent run or sweep given the same directory), or
- already holds another run's files, unless this run resumes (`ckpt_path=...`; `ckpt_path=auto`
  only where there is a last.ckpt to resume) or `overwrite_run_dir=true` lets the fresh run
  replace them. A failed attempt (error.txt, neither
  metrics.json nor a checkpoint) is no such run: the next attempt replaces its records.

The default directories end in `<date_time>_<process id>` (the `epn_run_id` resolver), so runs
started in the same second never meet in the first place.
"""

import fcntl
import os
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from epn_lightning.errors import USAGE_EXIT_STATUS, UserError, format_error
from epn_lightning.runs import (
    AUTO_CHECKPOINT,
    CHECKPOINT_DIR,
    ERROR_FILE,
    HYDRA_DIR,
    LAST_CHECKPOINT,
    METRICS_FILE,
    RUNNING_FILE,
    last_checkpoint,
)

RANK_VARIABLES: tuple[str, ...] = ("LOCAL_RANK", "RANK", "NODE_RANK", "SLURM_PROCID")
"""A process with one of these set to a non-zero value is another rank of a run (e.g. a DDP
child that Lightning starts with the parent's hydra.run.dir): it claims nothing."""

TELLING_RECORDS: tuple[str, ...] = (METRICS_FILE, CHECKPOINT_DIR + "/", RUNNING_FILE, HYDRA_DIR + "/")
"""Named first when a refusal lists what a directory holds."""

_held: dict[Path, int] = {}
"""Directory -> the open descriptor whose flock claims it (released at exit, or by `release`)."""


class RunDirectoryError(UserError):
    """A run or sweep directory another process holds, or that holds another run's files."""


def run_id() -> str:
    """The unique part of a default run directory's name: this process's id (resolver
    `epn_run_id`, cached, so a sweep's jobs share their launcher's value)."""
    return str(os.getpid())


def earlier_records(directory: Path) -> list[str]:
    """The entries of `directory` that belong to an earlier run, sorted (directories with a
    trailing `/`); [] for a missing or empty directory and for a failed attempt's records."""
    if not directory.is_dir():
        return []
    entries = sorted(directory.iterdir(), key=lambda p: p.name)
    checkpoints = directory / CHECKPOINT_DIR
    has_checkpoint = checkpoints.is_dir() and any(checkpoints.glob("*.ckpt"))
    failed = (directory / ERROR_FILE).is_file() and not (directory / METRICS_FILE).exists()
    if failed and not has_checkpoint:
        return []
    names = [p.name + ("/" if p.is_dir() else "") for p in entries]
    return sorted(
        names,
        key=lambda n: (n not in TELLING_RECORDS, TELLING_RECORDS.index(n) if n in TELLING_RECORDS else 0),
    )


def resumes(ckpt_path: object, directory: Path, what: str) -> bool:
    """Whether a run (`what` "run") or sweep ("sweep") with this `ckpt_path` continues what
    `directory` holds: any checkpoint path does; `auto` only where a last.ckpt exists (the run's
    own, or one of the sweep's jobs')."""
    if ckpt_path is None:
        return False
    if str(ckpt_path) != AUTO_CHECKPOINT:
        return True
    if what == "run":
        return last_checkpoint(directory).is_file()
    return any(directory.glob(f"*/{CHECKPOINT_DIR}/{LAST_CHECKPOINT}"))


def _lock(directory: Path, what: str) -> None:
    """Hold an exclusive flock on `directory` until the process ends (or `release`)."""
    directory.mkdir(parents=True, exist_ok=True)
    key = directory.resolve()
    if key in _held:
        return
    fd = os.open(key, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RunDirectoryError(
            directory,
            f"a {what} directory no other process is using",
            found="another process holding it (a run or sweep started with the same directory)",
            hint=f"give each concurrent {what} its own directory, or leave hydra.{what}.dir at its default",
        ) from None
    _held[key] = fd


def release(directory: Path) -> None:
    """Give up the claim on `directory` (the process's end does the same)."""
    fd = _held.pop(directory.resolve(), None)
    if fd is not None:
        os.close(fd)


def claim_directory(directory: Path, what: str, resuming: bool, overwrite: bool) -> None:
    """Lock `directory` (`what`: "run" or "sweep") for this process; RunDirectoryError when
    another process holds it, or when it holds another run's files and the run neither resumes
    nor may overwrite them."""
    _lock(directory, what)
    found = earlier_records(directory)
    if found and not (resuming or overwrite):
        release(directory)
        shown = ", ".join(found[:4]) + (f" and {len(found) - 4} more" if len(found) > 4 else "")
        raise RunDirectoryError(
            directory,
            f"a new or empty {what} directory",
            found=f"the files of another run ({shown})",
            hint=f"resume it with ckpt_path=last, choose another hydra.{what}.dir, "
            "or replace its records with overwrite_run_dir=true",
        )


class RunClaimCallback(Callback):
    """Claims `hydra.run.dir` (a run) or `hydra.sweep.dir` (a multirun) before Hydra writes into
    it; a refusal is printed as `<prog>: error: ...` and the process exits with status 2."""

    def __init__(self, prog: str = "epn-train") -> None:
        self.prog = prog

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._claim(config, "run")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._claim(config, "sweep")

    def on_run_end(self, config: DictConfig, **kwargs: Any) -> None:
        release(Path(str(config.hydra.run.dir)))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        release(Path(str(config.hydra.sweep.dir)))

    def _claim(self, config: DictConfig, what: str) -> None:
        if any(os.environ.get(name, "0") not in ("", "0") for name in RANK_VARIABLES):
            return  # rank 0 holds the directory for every rank
        directory = Path(str(OmegaConf.select(config, f"hydra.{what}.dir")))
        ckpt_path = OmegaConf.select(config, "ckpt_path", default=None)
        overwrite = bool(OmegaConf.select(config, "overwrite_run_dir", default=False))
        try:
            claim_directory(directory, what, resumes(ckpt_path, directory, what), overwrite)
        except RunDirectoryError as error:
            # Hydra turns a callback's exception into a warning and goes on: exit here instead
            print(format_error(self.prog, error), file=sys.stderr, flush=True)
            raise SystemExit(USAGE_EXIT_STATUS) from None
