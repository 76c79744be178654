"""The run-directory protocol: the files an `epn-train` / `epn-eval` job leaves in its directory
(`paths.output_dir`; in a Hydra multirun, the job's directory), and whether this process runs a
job of a multirun. Writers and readers (train.py, evaluate.py, report/) take the names from here.

    <run dir>/
      metrics.json             the test pass's metrics (report/metrics_json.py; docs/design.md)
      .test_extra_values.json  the test pass's breakdown, from the module to testpass.py (removed)
      checkpoints/             best-epochNN.ckpt and last.ckpt (conf/callbacks/default.yaml)
      .hydra/                  config.yaml and overrides.yaml, written by Hydra
      error.txt                why the job failed: epn-train's traceback, or the SweepReportCallback's
      FAILED                   a failure marker another tool may leave (its first line: the reason)
      running.json             while a multirun job runs: {"pid", "host", "started"}; its mtime is the
                               job's heartbeat (refreshed every HEARTBEAT_S while the process lives)

Imports nothing heavy (errors.py uses `in_multirun`); Hydra is imported when asked.
"""

import json
import os
import socket
import threading
import time
from datetime import datetime
from pathlib import Path

from epn_lightning.atomic import atomic_write_text

METRICS_FILE = "metrics.json"
TEST_EXTRA_VALUES_FILE = ".test_extra_values.json"
TEST_EXAMPLES_FILE = ".test_examples.json"
"""The figure examples the test pass picked (evaluation.FigureExamples), read back and removed."""
"""Values of the test pass that are not logged (the breakdown), handed to the evaluation."""
CHECKPOINT_DIR = "checkpoints"
LAST_CHECKPOINT = "last.ckpt"
"""Rewritten after every epoch (and every `trainer.checkpoint_every_n_steps`); `ckpt_path=last`."""
BEST_CHECKPOINT_PREFIX = "best-"
"""The best checkpoint by validation ADE is `checkpoints/best-epochNN.ckpt`."""
HYDRA_DIR = ".hydra"
ERROR_FILE = "error.txt"
"""Written into a job's directory by epn-train when the job fails; read by epn-report for the reason."""
FAILED_MARKER = "FAILED"
RUNNING_FILE = "running.json"
WANDB_RUN_ID_FILE = "wandb_run_id"
"""`<run dir>/wandb_run_id`: the id of the run's wandb run, written when the run starts; a resumed
run (`ckpt_path=...`) continues the wandb run it names."""
"""Written into a job's directory when the job starts (SweepReportCallback), removed when it ends:
{"pid": ..., "host": ..., "started": ISO time}; a thread of the job's process touches it every
HEARTBEAT_S, so its modification time says when the job was last known to be alive."""
HEARTBEAT_S = 60.0
"""How often a running job refreshes its marker's modification time."""
STALE_AFTER_S = 600.0
"""A marker not refreshed for this long is a job that stopped (killed with its node, cancelled by
SLURM): the bound for jobs of another host, whose process cannot be looked up."""
AUTO_CHECKPOINT = "auto"
"""`ckpt_path=auto`: resume from the run directory's checkpoints/last.ckpt if it has one, else
start fresh (epn-train; a requeued cluster job passes it again)."""


def metrics_path(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / METRICS_FILE


def extra_values_path(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / TEST_EXTRA_VALUES_FILE


def examples_path(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / TEST_EXAMPLES_FILE


def checkpoint_dir(run_dir: str | os.PathLike) -> Path:
    return Path(run_dir) / CHECKPOINT_DIR


def last_checkpoint(run_dir: str | os.PathLike) -> Path:
    return checkpoint_dir(run_dir) / LAST_CHECKPOINT


def best_checkpoints(run_dir: str | os.PathLike) -> list[Path]:
    """The run's `checkpoints/best-*.ckpt`, sorted by name (the latest epoch last)."""
    return sorted(checkpoint_dir(run_dir).glob(f"{BEST_CHECKPOINT_PREFIX}*.ckpt"))


def saved_config(run_dir: str | os.PathLike) -> Path:
    """The job's composed config, as Hydra saved it."""
    return Path(run_dir) / HYDRA_DIR / "config.yaml"


def saved_overrides(run_dir: str | os.PathLike) -> Path:
    """The job's command-line overrides, as Hydra saved them (a YAML list of `key=value`)."""
    return Path(run_dir) / HYDRA_DIR / "overrides.yaml"


def is_hydra_run(path: Path) -> bool:
    return (path / HYDRA_DIR).is_dir()


def write_error(run_dir: str | os.PathLike, text: str) -> Path:
    """Record why the job failed (a traceback, or any text; its reason line is `failure_reason`'s)."""
    return atomic_write_text(Path(run_dir) / ERROR_FILE, text)


def clear_error(run_dir: str | os.PathLike) -> None:
    """Forget an earlier attempt's failure (a new attempt starts in the same directory)."""
    (Path(run_dir) / ERROR_FILE).unlink(missing_ok=True)


def has_error(run_dir: str | os.PathLike) -> bool:
    return (Path(run_dir) / ERROR_FILE).exists()


def _reason_line(path: Path) -> str | None:
    """First non-empty line; for a Python traceback, its last line (the exception and message)."""
    text = path.read_text(encoding="utf-8", errors="replace") if path.is_file() else ""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    if not lines:
        return None
    return lines[-1] if lines[0].startswith("Traceback (most recent call last)") else lines[0]


def failure_reason(job: Path) -> str | None:
    """Why a job failed (error.txt, a FAILED marker, no metrics.json); None if it did not."""
    if (job / ERROR_FILE).is_file():
        return _reason_line(job / ERROR_FILE) or f"{ERROR_FILE} present (empty)"
    if (job / FAILED_MARKER).exists():
        return _reason_line(job / FAILED_MARKER) or f"{FAILED_MARKER} marker present"
    if not metrics_path(job).is_file():
        return f"no {METRICS_FILE} (the job did not finish)"
    return None


_heartbeats: dict[Path, threading.Event] = {}
"""Marker -> the event that stops its heartbeat thread (set by `remove_running_marker`)."""


def write_running_marker(job: Path, heartbeat_s: float = HEARTBEAT_S) -> None:
    """Mark `job` as started by this process (read back by `running_since`) and keep the
    marker's modification time fresh from a daemon thread until `remove_running_marker` or the
    process's end."""
    info = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": datetime.now().isoformat(timespec="seconds"),
    }
    marker = job / RUNNING_FILE
    atomic_write_text(marker, json.dumps(info) + "\n")
    stop = threading.Event()
    previous = _heartbeats.pop(marker, None)
    if previous is not None:
        previous.set()
    _heartbeats[marker] = stop
    beat = threading.Thread(target=_beat, args=(marker, stop, heartbeat_s), name="running-heartbeat")
    beat.daemon = True
    beat.start()


def _beat(marker: Path, stop: threading.Event, every_s: float) -> None:
    """Touch `marker` every `every_s` until `stop` is set or the marker is gone."""
    while not stop.wait(every_s):
        try:
            os.utime(marker)
        except OSError:
            return


def remove_running_marker(job: Path) -> None:
    marker = job / RUNNING_FILE
    stop = _heartbeats.pop(marker, None)
    if stop is not None:
        stop.set()
    marker.unlink(missing_ok=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by another user
        return True
    return True


def running_since(job: Path, stale_after_s: float = STALE_AFTER_S) -> tuple[str | None, str | None]:
    """(status text of a job still running, reason it stopped) from its running marker.

    (None, None) without a marker. The job stopped, (None, reason), when the marker's process is
    gone (this host), or when its heartbeat (the marker's modification time) is older than
    `stale_after_s` (any host: a job killed with its node or by the scheduler)."""
    marker = job / RUNNING_FILE
    if not marker.is_file():
        return None, None
    try:
        info = json.loads(marker.read_text(encoding="utf-8"))
        pid, host, started = int(info["pid"]), str(info["host"]), str(info["started"])
        silent_s = time.time() - marker.stat().st_mtime
    except (OSError, ValueError, KeyError, TypeError):
        return f"since an unknown time ({RUNNING_FILE} unreadable)", None
    if host == socket.gethostname() and not _process_alive(pid):
        return None, f"stopped without a result (process {pid} started {started} is gone)"
    if silent_s > stale_after_s:
        beat = datetime.fromtimestamp(marker.stat().st_mtime).isoformat(timespec="seconds")
        return None, (
            f"stopped without a result (process {pid} on {host} started {started}; "
            f"no heartbeat since {beat}, over {stale_after_s:.0f} s)"
        )
    return f"since {started} (process {pid} on {host})", None


def in_multirun() -> bool:
    """True inside a job of a Hydra multirun (the task function and the job callbacks), False
    in a single run and outside Hydra."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN
