"""The run-directory protocol (epn_lightning.runs): names, markers, failure reasons, multirun check."""

import subprocess
import sys
from pathlib import Path

from omegaconf import OmegaConf

from epn_lightning import runs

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
    callbacks = OmegaConf.load(ROOT / "conf" / "callbacks" / "default.yaml")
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
