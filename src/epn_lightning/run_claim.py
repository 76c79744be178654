"""Run and sweep directories that two processes cannot share (epn-train's `RunClaimCallback`).

Before Hydra writes anything into `hydra.run.dir` (or, for a multirun, `hydra.sweep.dir`) the
callback takes an exclusive lock for the lifetime of the process and refuses, in one
`epn-train: error:` line with exit status 2, a directory that

- another process holds (a concurrent run or sweep given the same directory), or
- already holds another run's files, unless this run resumes (`ckpt_path=...`; `ckpt_path=auto`
  only where there is a last.ckpt to resume) or `overwrite_run_dir=true` lets the fresh run
  replace them. A failed attempt (error.txt, neither metrics.json nor a checkpoint) is no such
  run: the next attempt replaces its records.

The lock is an flock on `.<name>.claim` beside the directory, a file opened for writing, as NFS
requires for an exclusive lock (a directory cannot be opened so); it is removed on release. On a
file system without locks the run goes on unlocked, with a warning.

The default directories end in `<date_time>_<process id>`, or under SLURM in the job's id and
srun step (the `epn_run_id` resolver), so runs started in the same second never meet, and every
rank of an srun step (and a requeued job) finds the same directory. The ranks other than 0 of an
srun step wait until rank 0 has claimed it before Hydra writes into it.
"""

import atexit
import errno
import fcntl
import json
import os
import socket
import sys
import time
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

CLAIM_WAIT_S = 600.0
"""How long a rank other than 0 of an srun step waits for rank 0's claim."""

_held: dict[Path, int] = {}
"""Directory -> the open descriptor of its claim file, flocked (released at exit, or by `release`)."""


class RunDirectoryError(UserError):
    """A run or sweep directory another process holds, or that holds another run's files."""


def slurm_job() -> str | None:
    """This process's SLURM job: `<array job>_<task>` in a job array, else SLURM_JOB_ID; None
    outside SLURM."""
    array_job, task = os.environ.get("SLURM_ARRAY_JOB_ID"), os.environ.get("SLURM_ARRAY_TASK_ID")
    if array_job and task:
        return f"{array_job}_{task}"
    return os.environ.get("SLURM_JOB_ID") or None


def run_id(stamp: str = "") -> str:
    """The unique part of a default run directory's name (resolver `epn_run_id`, cached, so a
    sweep's jobs share their launcher's value). Under SLURM `slurm-<job>[.<srun step>]`, the
    same for every rank of the step and for the job after a requeue; elsewhere `<stamp>_<pid>`
    (`stamp`: the date and time Hydra's `now` gives), or the process id alone."""
    job = slurm_job()
    if job is not None:
        step = os.environ.get("SLURM_STEP_ID")
        return f"slurm-{job}" + (f".{step}" if step else "")
    return f"{stamp}_{os.getpid()}" if stamp else str(os.getpid())


def claim_file(directory: Path) -> Path:
    """The lock file of `directory`'s claim: `.<name>.claim` beside it, so that the directory
    holds only its run's records."""
    resolved = directory.resolve()
    return resolved.parent / f".{resolved.name}.claim"


def claimant() -> dict[str, Any]:
    """Who claims: this process, its host and, under SLURM, the job's srun step and attempt
    (SLURM_RESTART_COUNT: a requeued job's count)."""
    step = os.environ.get("SLURM_STEP_ID")
    job = slurm_job()
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "slurm_step": None if job is None else f"{job}.{step or ''}",
        "attempt": os.environ.get("SLURM_RESTART_COUNT", "0"),
    }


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


def _lock(directory: Path, what: str) -> str | None:
    """Hold an exclusive flock on `directory`'s claim file until the process ends (or `release`).
    Returns a warning when the file system offers no lock (the directory stays unclaimed)."""
    directory.mkdir(parents=True, exist_ok=True)
    key = directory.resolve()
    if key in _held:
        return None
    path = claim_file(key)
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as error:
            return _unlocked(key, what, error)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunDirectoryError(
                directory,
                f"a {what} directory no other process is using",
                found="another process holding it (a run or sweep started with the same directory)",
                hint=f"give each concurrent {what} its own directory, "
                f"or leave hydra.{what}.dir at its default",
            ) from None
        except OSError as error:
            os.close(fd)
            if error.errno not in (errno.ENOSYS, errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                raise
            return _unlocked(key, what, error)
        try:
            current = os.stat(path)
        except FileNotFoundError:
            current = None
        if current is not None and os.path.samestat(current, os.fstat(fd)):
            break
        os.close(fd)  # a releasing holder removed the file after we opened it: lock the new one
    _held[key] = fd
    return None


def _unlocked(directory: Path, what: str, error: OSError) -> str:
    return (
        f"{directory}: not locked ({error.strerror}); two runs given this {what} directory are not kept apart"
    )


def _record_claim(directory: Path) -> None:
    """Write `claimant()` into the held claim file (the ranks of an srun step wait for it)."""
    fd = _held.get(directory.resolve())
    if fd is None:
        return
    os.ftruncate(fd, 0)
    os.pwrite(fd, (json.dumps(claimant()) + "\n").encode(), 0)
    os.fsync(fd)


def release(directory: Path) -> None:
    """Give up the claim on `directory` and remove its claim file (the process's end does the same)."""
    key = directory.resolve()
    fd = _held.pop(key, None)
    if fd is None:
        return
    path = claim_file(key)
    try:
        if os.path.samestat(os.stat(path), os.fstat(fd)):
            path.unlink()
    except OSError:
        pass
    os.close(fd)


@atexit.register
def _release_all() -> None:
    for directory in list(_held):
        release(directory)


def claim_directory(directory: Path, what: str, resuming: bool, overwrite: bool) -> str | None:
    """Lock `directory` (`what`: "run" or "sweep") for this process; RunDirectoryError when
    another process holds it, or when it holds another run's files and the run neither resumes
    nor may overwrite them. Returns a warning when the directory could not be locked."""
    warning = _lock(directory, what)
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
    _record_claim(directory)
    return warning


def srun_rank() -> bool:
    """True in a rank other than 0 that srun started itself (not a child Lightning launched with
    LOCAL_RANK): it starts beside rank 0 and must not write before rank 0 has claimed."""
    return os.environ.get("SLURM_PROCID", "0") not in ("", "0") and "LOCAL_RANK" not in os.environ


def wait_for_claim(directory: Path, timeout_s: float = CLAIM_WAIT_S, poll_s: float = 0.5) -> None:
    """Wait until rank 0 of this srun step (same SLURM step and attempt) has claimed `directory`;
    RunDirectoryError after `timeout_s` without its claim."""
    mine = claimant()
    path = claim_file(directory)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            info = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            info = None
        if isinstance(info, dict) and all(info.get(k) == mine[k] for k in ("slurm_step", "attempt")):
            return
        if time.monotonic() >= deadline:
            raise RunDirectoryError(
                directory,
                f"a directory rank 0 of SLURM step {mine['slurm_step']} claims within {timeout_s:.0f} s",
                found="no claim",
                hint="rank 0 failed or was refused: its error line says why",
            )
        time.sleep(poll_s)


class RunClaimCallback(Callback):
    """Claims `hydra.run.dir` (a run) or `hydra.sweep.dir` (a multirun) before Hydra writes into
    it; a refusal is printed as `<prog>: error: ...` and the process exits with status 2. With
    `resumable=False` a `ckpt_path` never makes a used directory acceptable: only
    `overwrite_run_dir=true` does."""

    def __init__(self, prog: str = "epn-train", resumable: bool = True) -> None:
        self.prog = prog
        self.resumable = resumable  # False: ckpt_path is what the command reads (epn-eval, epn-predict)

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._claim(config, "run")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self._claim(config, "sweep")

    def on_run_end(self, config: DictConfig, **kwargs: Any) -> None:
        release(Path(str(config.hydra.run.dir)))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        release(Path(str(config.hydra.sweep.dir)))

    def _claim(self, config: DictConfig, what: str) -> None:
        directory = Path(str(OmegaConf.select(config, f"hydra.{what}.dir")))
        try:
            if any(os.environ.get(name, "0") not in ("", "0") for name in RANK_VARIABLES):
                if srun_rank():
                    wait_for_claim(directory)
                return  # rank 0 holds the directory for every rank
            ckpt_path = OmegaConf.select(config, "ckpt_path", default=None)
            overwrite = bool(OmegaConf.select(config, "overwrite_run_dir", default=False))
            resuming = self.resumable and resumes(ckpt_path, directory, what)
            warning = claim_directory(directory, what, resuming, overwrite)
        except RunDirectoryError as error:
            # Hydra turns a callback's exception into a warning and goes on: exit here instead
            print(format_error(self.prog, error), file=sys.stderr, flush=True)
            raise SystemExit(USAGE_EXIT_STATUS) from None
        if warning is not None:
            print(f"{self.prog}: warning: {warning}", file=sys.stderr, flush=True)
