"""End-to-end `epn-train` runs on the bundled data: outputs, resume, DDP, constant velocity."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from epn_lightning.report.figures import PREDICTIONS_SIZE_PX
from epn_lightning.runs import failure_reason
from tests.run_helpers import FAST, assert_same_metrics, png_size, read_csv, read_metrics, run_train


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
    csv_header = (run_dir / "csv" / "metrics.csv").read_text().splitlines()[0].split(",")
    assert {"epoch", "train/loss", "val/ade_5s", "test/rmse_5s"} <= set(csv_header)
    offline_runs = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(offline_runs) == 1
    logged_images = list((offline_runs[0] / "files" / "media" / "images").rglob("test/figures/*.png"))
    assert len(logged_images) == 2  # predictions.png and rmse_over_horizon.png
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


@pytest.mark.slow
def test_resume_equals_uninterrupted(tmp_path: Path, shared_cache_dir: Path) -> None:
    common = [*FAST, "logger=csv", "model=epn_r", "seed=7"]
    full = tmp_path / "full"
    run_train(full, shared_cache_dir, *common, "trainer.max_epochs=2")
    part = tmp_path / "part"
    run_train(part, shared_cache_dir, *common, "trainer.max_epochs=1", "test_after_fit=false")
    run_train(part, shared_cache_dir, *common, "trainer.max_epochs=2", "ckpt_path=last")
    resumed, uninterrupted = read_metrics(part), read_metrics(full)
    assert_same_metrics(resumed, uninterrupted)
    # metrics.csv keeps the first attempt's epoch and matches the uninterrupted run's, epoch by epoch
    resumed_val, uninterrupted_val = val_ade_by_epoch(part), val_ade_by_epoch(full)
    assert sorted(resumed_val) == sorted(uninterrupted_val) == [0, 1]
    for epoch, value in uninterrupted_val.items():
        assert resumed_val[epoch] == pytest.approx(value, rel=1e-5), epoch


@pytest.mark.slow
def test_a_fresh_run_in_a_reused_directory_replaces_the_earlier_records(
    tmp_path: Path, shared_cache_dir: Path
) -> None:
    """A failed attempt (ckpt_path=last without a checkpoint: a clear error, kept in error.txt),
    then fresh runs in one hydra.run.dir: the first success replaces the failed attempt (epn-report
    sees a finished job); a second fresh run is refused in one line and leaves the finished run's
    records as they were; with overwrite_run_dir=true it replaces them and metrics.csv holds its
    test pass only."""
    run_dir = tmp_path / "reused"
    with pytest.raises(
        AssertionError,
        match=r"last.ckpt: expected the last.ckpt of a run \(ckpt_path=last\), found no such file",
    ):
        run_train(run_dir, shared_cache_dir, *FAST, "logger=csv", "model=epn_r", "ckpt_path=last")
    assert failure_reason(run_dir) is not None
    assert "ckpt_path=last" in (run_dir / "error.txt").read_text()
    fresh = [*FAST, "logger=csv", "model=constant_velocity"]
    run_train(run_dir, shared_cache_dir, *fresh, "seed=1")
    assert failure_reason(run_dir) is None and (run_dir / "metrics.json").is_file()
    metrics = (run_dir / "metrics.json").read_bytes()
    with pytest.raises(AssertionError) as refused:
        run_train(run_dir, shared_cache_dir, *fresh, "seed=2")
    assert (
        f"epn-train: error: {run_dir}: expected a new or empty run directory, "
        "found the files of another run (metrics.json, .hydra/" in str(refused.value)
    )
    assert "Traceback" not in str(refused.value)
    assert "- seed=1" in (run_dir / ".hydra" / "overrides.yaml").read_text()
    assert (run_dir / "metrics.json").read_bytes() == metrics and failure_reason(run_dir) is None
    result = run_train(run_dir, shared_cache_dir, *fresh, "seed=2", "overwrite_run_dir=true")
    assert "removed the metrics of the earlier run" in result.stderr + result.stdout
    assert "- seed=2" in (run_dir / ".hydra" / "overrides.yaml").read_text()
    test_rows = [row for row in read_csv(run_dir / "csv" / "metrics.csv")[1] if row.get("test/rmse_5s")]
    assert len(test_rows) == 1


def val_ade_by_epoch(run_dir: Path) -> dict[int, float]:
    """Epoch -> val/ade_5s from the run's csv/metrics.csv."""
    rows = [row for row in read_csv(run_dir / "csv" / "metrics.csv")[1] if row.get("val/ade_5s")]
    assert len({row["epoch"] for row in rows}) == len(rows), "one validation row per epoch"
    return {int(row["epoch"]): float(row["val/ade_5s"]) for row in rows}


@pytest.mark.slow
def test_ddp_sim_matches_one_process(tmp_path: Path, shared_cache_dir: Path) -> None:
    """Two ddp_spawn processes evaluate the same test split to the same metrics as one."""
    common = [*FAST, "logger=csv", "model=constant_velocity", "trainer.limit_test_batches=null"]
    one = tmp_path / "one"
    run_train(one, shared_cache_dir, *common)
    two = tmp_path / "two"
    run_train(two, shared_cache_dir, *common, "trainer=ddp_sim")
    assert_same_metrics(read_metrics(two), read_metrics(one))
    # predictions.png from the examples rank 0's worker collected in its test pass
    assert png_size(two / "predictions.png") == PREDICTIONS_SIZE_PX
    assert not list(two.glob(".test_*"))


@pytest.mark.slow
def test_ddp_sim_fit_of_a_learned_variant(tmp_path: Path, shared_cache_dir: Path) -> None:
    """2 ddp_spawn processes fit PCS-LSTM: every rank ends with the same weights, and the
    run's test metrics (sharded over the ranks, losses synced) equal one process evaluating
    the same checkpoint on the same data."""
    run_dir = tmp_path / "ddp"
    probe = tmp_path / "probe"
    common = ["data.limit_samples=1500", "trainer.limit_test_batches=null", "seed=3"]
    run_train(
        run_dir,
        shared_cache_dir,
        *FAST,
        *common,
        "logger=csv",
        "model=pcs_lstm",
        "trainer=ddp_sim",
        "+callbacks.digest._target_=tests.ddp_probe.ParameterDigest",
        f"+callbacks.digest.out_dir={probe}",
    )
    digests = {p.name: p.read_text() for p in probe.glob("params-rank*.txt")}
    assert sorted(digests) == ["params-rank0.txt", "params-rank1.txt"]
    assert len(set(digests.values())) == 1
    (best,) = (run_dir / "checkpoints").glob("best-*.ckpt")
    out = tmp_path / "eval"
    command = [sys.executable, "-m", "epn_lightning.evaluate", f"hydra.run.dir={out}"]
    command += [f"paths.cache_dir={shared_cache_dir}", f"ckpt_path={best}", *common]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    ddp, single = read_metrics(run_dir), read_metrics(out)
    assert_same_metrics(ddp, single)
    assert logged_test_loss(run_dir) == pytest.approx(logged_test_loss(out), rel=1e-5)  # synced: both halves


def logged_test_loss(run_dir: Path) -> float:
    """The test/loss a run's CSV logger recorded."""
    (path,) = run_dir.glob("**/metrics.csv")
    _, rows = read_csv(path)
    (value,) = [float(row["test/loss"]) for row in rows if row.get("test/loss")]
    return value


def train_command(run_dir: Path, cache: Path, *overrides: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "epn_lightning.train",
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={cache}",
        f"paths.log_dir={run_dir.parent}",
        *overrides,
    ]


@pytest.mark.slow
def test_run_killed_mid_epoch_resumes_exactly(tmp_path: Path, shared_cache_dir: Path) -> None:
    """SIGKILL after a mid-epoch last.ckpt (trainer.checkpoint_every_n_steps), then resume: the
    final metrics and every epoch's validation equal an uninterrupted run with the same seed."""
    batches = 24
    common = [
        "debug=fast",
        "data.limit_samples=3000",
        f"trainer.limit_train_batches={batches}",
        "trainer.limit_val_batches=2",
        "logger=csv",
        "model=epn_r",
        "seed=5",
        "trainer.max_epochs=2",
        "trainer.checkpoint_every_n_steps=4",
    ]
    full = tmp_path / "full"
    run_train(full, shared_cache_dir, *common)
    part = tmp_path / "part"
    last = part / "checkpoints" / "last.ckpt"
    process = subprocess.Popen(
        train_command(part, shared_cache_dir, *common), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 300
        while not last.exists() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)  # let the writer finish the file it just created
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    checkpoint = torch.load(last, map_location="cpu", weights_only=True)
    assert 0 < checkpoint["global_step"] % batches, "the kill must come mid-epoch"
    assert not (part / "metrics.json").exists()
    run_train(part, shared_cache_dir, *common, "ckpt_path=last")
    assert_same_metrics(read_metrics(part), read_metrics(full))
    resumed, uninterrupted = val_ade_by_epoch(part), val_ade_by_epoch(full)
    assert resumed.keys() == uninterrupted.keys() == {0, 1}
    for epoch, value in uninterrupted.items():
        assert resumed[epoch] == pytest.approx(value, rel=1e-5), epoch


def test_step_checkpoint_setting_is_checked(tmp_path: Path, shared_cache_dir: Path) -> None:
    with pytest.raises(
        AssertionError, match="config trainer.checkpoint_every_n_steps: expected a positive integer"
    ):
        run_train(
            tmp_path / "bad", shared_cache_dir, *FAST, "logger=csv", "trainer.checkpoint_every_n_steps=0"
        )


@pytest.mark.slow
def test_last_checkpoint_is_the_last_epoch_not_the_best(tmp_path: Path, shared_cache_dir: Path) -> None:
    """lr = 0 and a deterministic (most-likely) model: validation never improves after epoch 0, so
    the best checkpoint is epoch 0 while last.ckpt must hold epoch 2 (resume continues from there)."""
    run_dir = tmp_path / "last"
    run_train(
        run_dir,
        shared_cache_dir,
        *FAST,
        "logger=csv",
        "model=pcs_lstm_va",
        "model.lr=0",
        "trainer.max_epochs=3",
    )
    checkpoints = run_dir / "checkpoints"
    assert sorted(p.name for p in checkpoints.iterdir()) == ["best-epoch00.ckpt", "last.ckpt"]
    last = torch.load(checkpoints / "last.ckpt", map_location="cpu", weights_only=False)
    best = torch.load(checkpoints / "best-epoch00.ckpt", map_location="cpu", weights_only=False)
    assert (last["epoch"], best["epoch"]) == (2, 0)
    assert last["global_step"] == 3 * best["global_step"] > 0
