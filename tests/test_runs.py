"""The run-directory protocol (epn_lightning.runs): names, markers, failure reasons, multirun check."""

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from omegaconf import OmegaConf

from epn_lightning import runs
from epn_lightning.conf_path import CONFIG_DIR

ROOT = Path(__file__).resolve().parents[1]


def test_paths_of_a_run_directory(tmp_path: Path) -> None:
    assert runs.metrics_path(tmp_path) == tmp_path / "metrics.json"
    assert runs.extra_values_path(tmp_path) == tmp_path / ".test_extra_values.json"
    assert runs.last_checkpoint(tmp_path) == tmp_path / "checkpoints" / "last.ckpt"
    assert runs.saved_config(tmp_path) == tmp_path / ".hydra" / "config.yaml"
    assert runs.saved_overrides(tmp_path) == tmp_path / ".hydra" / "overrides.yaml"
    assert runs.best_checkpoints(tmp_path) == [] and not runs.is_hydra_run(tmp_path)
    for name in ("best-epoch03.ckpt", "best-epoch01.ckpt", "last.ckpt"):
        (tmp_path / "checkpoints").mkdir(exist_ok=True)
        (tmp_path / "checkpoints" / name).touch()
    assert [p.name for p in runs.best_checkpoints(tmp_path)] == ["best-epoch01.ckpt", "best-epoch03.ckpt"]


def test_the_checkpoint_callbacks_write_where_runs_looks() -> None:
    """conf/callbacks/default.yaml names the checkpoint directory and files runs.py reads."""
    callbacks = OmegaConf.load(Path(CONFIG_DIR) / "callbacks" / "default.yaml")
    for name in ("model_checkpoint", "last_checkpoint"):
        dirpath = OmegaConf.to_container(callbacks[name])["dirpath"]  # unresolved: ${paths.output_dir}/...
        assert dirpath == "${paths.output_dir}/" + runs.CHECKPOINT_DIR
    assert f"{callbacks.last_checkpoint.filename}.ckpt" == runs.LAST_CHECKPOINT
    assert str(callbacks.model_checkpoint.filename).startswith(runs.BEST_CHECKPOINT_PREFIX)


def test_error_file_written_cleared_and_read_back(tmp_path: Path) -> None:
    job = tmp_path / "0_epn"
    assert runs.failure_reason(tmp_path) == "no metrics.json (the job did not finish)"
    runs.write_error(job, "Traceback (most recent call last):\n  File x\nValueError: bad k\n")
    assert runs.has_error(job) and runs.failure_reason(job) == "ValueError: bad k"
    runs.clear_error(job)
    runs.clear_error(job)  # nothing to clear is fine
    assert not runs.has_error(job)
    (job / runs.FAILED_MARKER).write_text("\n  out of memory\n")
    assert runs.failure_reason(job) == "out of memory"
    (job / runs.FAILED_MARKER).unlink()
    runs.metrics_path(job).write_text("{}")
    assert runs.failure_reason(job) is None


def test_running_marker_of_this_process(tmp_path: Path) -> None:
    assert runs.running_since(tmp_path) == (None, None)
    runs.write_running_marker(tmp_path)
    running, stopped = runs.running_since(tmp_path)
    assert stopped is None and running is not None and running.startswith("since ")
    runs.remove_running_marker(tmp_path)
    runs.remove_running_marker(tmp_path)
    assert runs.running_since(tmp_path) == (None, None)


def test_not_in_a_multirun_outside_hydra() -> None:
    assert runs.in_multirun() is False


def test_runs_and_errors_import_without_hydra_or_torch() -> None:
    """errors.py (every console script's first import) and runs.py stay cheap to import."""
    code = (
        "import sys, epn_lightning.errors, epn_lightning.runs; "
        "heavy = [m for m in ('hydra', 'torch', 'lightning', 'omegaconf', 'numpy') if m in sys.modules]; "
        "print(heavy); sys.exit(1 if heavy else 0)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env={"PYTHONPATH": str(ROOT / "src")}
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_a_marker_without_heartbeat_expires(tmp_path: Path) -> None:
    """Another host's job: running while its marker is fresh, stopped once older than the bound."""
    marker = tmp_path / runs.RUNNING_FILE
    marker.write_text(json.dumps({"pid": 1, "host": "node-17", "started": "2026-01-01T00:00:00"}))
    assert runs.running_since(tmp_path) == ("since 2026-01-01T00:00:00 (process 1 on node-17)", None)
    old = time.time() - runs.STALE_AFTER_S - 60
    os.utime(marker, (old, old))
    running, stopped = runs.running_since(tmp_path)
    assert running is None and stopped is not None
    assert stopped.startswith("stopped without a result (process 1 on node-17 started 2026-01-01T00:00:00;")
    assert f"over {runs.STALE_AFTER_S:.0f} s)" in stopped
    info = json.loads(marker.read_text())
    marker.write_text(json.dumps({**info, "host": socket.gethostname(), "pid": os.getpid()}))
    os.utime(marker, (old, old))  # this host, a live process: the heartbeat still decides
    assert runs.running_since(tmp_path)[0] is None


def heartbeat_threads() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.name == "running-heartbeat"}


def test_a_running_job_refreshes_its_marker_until_it_ends(tmp_path: Path) -> None:
    before = heartbeat_threads()
    runs.write_running_marker(tmp_path, heartbeat_s=0.05)
    (beat,) = heartbeat_threads() - before
    marker = tmp_path / runs.RUNNING_FILE
    old = time.time() - runs.STALE_AFTER_S - 60
    os.utime(marker, (old, old))
    deadline = time.monotonic() + 5
    while marker.stat().st_mtime == old and time.monotonic() < deadline:
        time.sleep(0.02)
    assert marker.stat().st_mtime > time.time() - 5
    assert runs.running_since(tmp_path)[0] is not None
    runs.remove_running_marker(tmp_path)
    beat.join(timeout=5)
    assert not beat.is_alive() and not marker.exists()
