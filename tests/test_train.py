"""End-to-end `epn-train` runs on the bundled data: outputs, resume, DDP, constant velocity."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

FAST = [
    "debug=fast",
    "data.limit_samples=1500",
    "trainer.limit_train_batches=3",
    "trainer.limit_val_batches=2",
]


def run_train(
    run_dir: Path, cache: Path, *overrides: str, module: str = "epn_lightning.train"
) -> subprocess.CompletedProcess:
    command = [
        sys.executable,
        "-m",
        module,
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={cache}",
        f"paths.log_dir={run_dir.parent}",
        *overrides,
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    if result.returncode != 0:
        raise AssertionError(f"{' '.join(command)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-6000:]}")
    return result


def read_metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


def test_train_writes_run_directory(tmp_path: Path, shared_cache_dir: Path) -> None:
    run_dir = tmp_path / "epn"
    run_train(run_dir, shared_cache_dir, *FAST, "logger=default", "data=highd", "model=epn")
    metrics = read_metrics(run_dir)
    assert metrics["protocol"].startswith("best-of-6") and metrics["k"] == 6
    assert set(metrics["rmse"]) == {"1s", "2s", "3s", "4s", "5s"}
    assert 0 < metrics["rmse"]["1s"] < metrics["rmse"]["5s"]
    assert metrics["samples"] > 0 and 0.0 <= metrics["miss_rate"] <= 1.0
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()
    assert list((run_dir / "checkpoints").glob("best-*.ckpt"))
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    assert (run_dir / "csv" / "metrics.csv").read_text().startswith("epoch") or "val/ade_5s" in (
        run_dir / "csv" / "metrics.csv"
    ).read_text()
    offline_runs = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(offline_runs) == 1
    for name in (
        "rmse.md",
        "rmse.csv",
        "ade_fde.md",
        "ade_fde.csv",
        "predictions.png",
        "rmse_over_horizon.png",
    ):
        assert (run_dir / name).stat().st_size > 0, name


def test_constant_velocity_evaluates_without_training(tmp_path: Path, shared_cache_dir: Path) -> None:
    run_dir = tmp_path / "cv"
    run_train(run_dir, shared_cache_dir, *FAST, "logger=csv", "model=constant_velocity")
    metrics = read_metrics(run_dir)
    assert metrics["k"] == 1 and metrics["protocol"] == "unimodal"
    assert not (run_dir / "checkpoints" / "last.ckpt").exists()


def test_resume_equals_uninterrupted(tmp_path: Path, shared_cache_dir: Path) -> None:
    common = [*FAST, "logger=csv", "model=epn_r", "seed=7"]
    full = tmp_path / "full"
    run_train(full, shared_cache_dir, *common, "trainer.max_epochs=2")
    part = tmp_path / "part"
    run_train(part, shared_cache_dir, *common, "trainer.max_epochs=1", "test_after_fit=false")
    run_train(part, shared_cache_dir, *common, "trainer.max_epochs=2", "ckpt_path=last")
    resumed, uninterrupted = read_metrics(part), read_metrics(full)
    assert_same_metrics(resumed, uninterrupted)


def assert_same_metrics(a: dict, b: dict, rel: float = 1e-5) -> None:
    """Equal protocol, k and sample count; every figure equal to float32 summation precision."""
    assert (a["protocol"], a["k"], a["samples"]) == (b["protocol"], b["k"], b["samples"])
    assert a["miss_rate"] == pytest.approx(b["miss_rate"], rel=rel)
    for quantity in ("rmse", "ade", "fde"):
        assert a[quantity].keys() == b[quantity].keys()
        for horizon, value in b[quantity].items():
            assert a[quantity][horizon] == pytest.approx(value, rel=rel), (quantity, horizon)


def test_resume_without_checkpoint_is_a_clear_error(tmp_path: Path, shared_cache_dir: Path) -> None:
    with pytest.raises(AssertionError, match="ckpt_path=last: no .*last.ckpt"):
        run_train(tmp_path / "none", shared_cache_dir, *FAST, "logger=csv", "ckpt_path=last")
    assert "ckpt_path=last" in (tmp_path / "none" / "error.txt").read_text()


@pytest.mark.slow
def test_ddp_sim_matches_one_process(tmp_path: Path, shared_cache_dir: Path) -> None:
    """Two ddp_spawn processes evaluate the same test split to the same metrics as one."""
    common = [*FAST, "logger=csv", "model=constant_velocity", "trainer.limit_test_batches=null"]
    one = tmp_path / "one"
    run_train(one, shared_cache_dir, *common)
    two = tmp_path / "two"
    run_train(two, shared_cache_dir, *common, "trainer=ddp_sim")
    assert_same_metrics(read_metrics(two), read_metrics(one))
