"""Cluster-safe runs and sweeps: ckpt_path=auto, run directories under SLURM, the claim of a
directory (a lock file beside it) by rank 0 of an srun step, and a submitit job requeued after a
pre-emption signal that resumes from its last.ckpt. The cache lock: test_cache.py; running
markers that expire: test_runs.py."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from epn_lightning import runs
from epn_lightning.checkpoints import CheckpointMismatchError
from epn_lightning.run_claim import (
    RunClaimCallback,
    RunDirectoryError,
    claim_directory,
    claim_file,
    release,
    run_id,
    wait_for_claim,
)
from epn_lightning.train import read_resume
from tests.run_helpers import assert_same_metrics, read_metrics
from tests.test_configs import compose_train
from tests.test_sweep import TINY
from tests.test_train import val_ade_by_epoch

SLURM_VARIABLES = (
    "SLURM_JOB_ID",
    "SLURM_ARRAY_JOB_ID",
    "SLURM_ARRAY_TASK_ID",
    "SLURM_STEP_ID",
    "SLURM_PROCID",
    "SLURM_RESTART_COUNT",
    "LOCAL_RANK",
    "RANK",
    "NODE_RANK",
)


@pytest.fixture
def no_slurm(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    for name in SLURM_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


@pytest.fixture
def run_dir(tmp_path: Path) -> Iterator[Path]:
    path = tmp_path / "run"
    yield path
    release(path)


def test_run_id_is_the_slurm_job_and_step(no_slurm: pytest.MonkeyPatch) -> None:
    stamp = "2026-01-02_03-04-05"
    assert run_id(stamp) == f"{stamp}_{os.getpid()}" and run_id() == str(os.getpid())
    no_slurm.setenv("SLURM_JOB_ID", "4242")
    assert run_id(stamp) == "slurm-4242"  # the batch script: no srun step
    no_slurm.setenv("SLURM_STEP_ID", "0")
    assert run_id(stamp) == run_id("2026-01-02_03-04-06") == "slurm-4242.0"
    no_slurm.setenv("SLURM_ARRAY_JOB_ID", "4200")
    no_slurm.setenv("SLURM_ARRAY_TASK_ID", "7")
    assert run_id(stamp) == "slurm-4200_7.0"


def test_every_rank_of_an_srun_step_composes_the_same_run_directory(no_slurm: pytest.MonkeyPatch) -> None:
    from hydra.core.hydra_config import HydraConfig

    no_slurm.setenv("SLURM_JOB_ID", "4242")
    no_slurm.setenv("SLURM_STEP_ID", "1")
    dirs = []
    for rank in ("0", "1"):
        no_slurm.setenv("SLURM_PROCID", rank)
        cfg = compose_train([])
        HydraConfig.instance().set_config(cfg)
        dirs.append((str(cfg.hydra.run.dir), str(cfg.hydra.sweep.dir)))
        time.sleep(1.05)  # the ranks start in different seconds: Hydra's `now` differs
    assert dirs[0] == dirs[1]
    assert dirs[0][0].endswith("/train/highd/epn/slurm-4242.1") and dirs[0][1].endswith("/slurm-4242.1")


def finished_run(path: Path, last: bool) -> Path:
    (path / ".hydra").mkdir(parents=True)
    (path / "metrics.json").write_text("{}")
    if last:
        (path / "checkpoints").mkdir()
        (path / "checkpoints" / "last.ckpt").write_bytes(b"x")
    return path


def claim_config(directory: Path, what: str, ckpt_path: str | None, overwrite: bool = False):
    return OmegaConf.create(
        {"ckpt_path": ckpt_path, "overwrite_run_dir": overwrite, "hydra": {what: {"dir": str(directory)}}}
    )


def test_auto_resumes_a_directory_with_a_last_ckpt_and_refuses_one_without(
    tmp_path: Path, no_slurm: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    callback = RunClaimCallback()
    without = finished_run(tmp_path / "without", last=False)
    with pytest.raises(SystemExit) as exited:
        callback.on_run_start(claim_config(without, "run", "auto"))
    assert exited.value.code == 2
    assert capsys.readouterr().err.splitlines()[0] == (
        f"epn-train: error: {without}: expected a new or empty run directory, "
        "found the files of another run (metrics.json, .hydra/)"
    )
    callback.on_run_start(claim_config(without, "run", "auto", overwrite=True))
    callback.on_run_end(claim_config(without, "run", "auto"))
    with_last = finished_run(tmp_path / "with", last=True)
    callback.on_run_start(claim_config(with_last, "run", "auto"))  # a resume
    callback.on_run_end(claim_config(with_last, "run", "auto"))
    sweep = tmp_path / "sweep"
    finished_run(sweep / "0_epn", last=False)
    with pytest.raises(SystemExit):
        callback.on_multirun_start(claim_config(sweep, "sweep", "auto"))
    (sweep / "0_epn" / "checkpoints").mkdir()
    (sweep / "0_epn" / "checkpoints" / "last.ckpt").write_bytes(b"x")
    callback.on_multirun_start(claim_config(sweep, "sweep", "auto"))  # a job resumes: the sweep does
    callback.on_multirun_end(claim_config(sweep, "sweep", "auto"))


def test_the_claim_is_a_lock_file_beside_the_directory(run_dir: Path, no_slurm: pytest.MonkeyPatch) -> None:
    """A file opened for writing (NFS locks no directory opened read-only), outside the run
    directory, naming the claimant, and removed on release."""
    claim_directory(run_dir, "run", resuming=False, overwrite=False)
    lock = claim_file(run_dir)
    assert lock == run_dir.parent / ".run.claim" and list(run_dir.iterdir()) == []
    assert json.loads(lock.read_text())["pid"] == os.getpid()
    release(run_dir)
    assert not lock.exists()


def test_ranks_of_an_srun_step_wait_for_rank_zeros_claim(run_dir: Path, no_slurm: pytest.MonkeyPatch) -> None:
    no_slurm.setenv("SLURM_JOB_ID", "77")
    no_slurm.setenv("SLURM_STEP_ID", "0")
    no_slurm.setenv("SLURM_PROCID", "1")
    no_slurm.setenv("SLURM_RESTART_COUNT", "1")
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    stale = {"pid": 1, "host": "node-1", "slurm_step": "77.0", "attempt": "0"}  # before the requeue
    claim_file(run_dir).write_text(json.dumps(stale))
    with pytest.raises(RunDirectoryError, match="expected a directory rank 0 of SLURM step 77.0 claims"):
        wait_for_claim(run_dir, timeout_s=0.3, poll_s=0.05)
    claim_file(run_dir).unlink()
    rank0 = threading.Timer(0.4, claim_directory, (run_dir, "run", False, False))
    started = time.monotonic()
    rank0.start()
    try:
        RunClaimCallback().on_run_start(claim_config(run_dir, "run", None))  # rank 1: waits
        waited = time.monotonic() - started
    finally:
        rank0.join()
    assert 0.35 < waited < 5.0
    assert json.loads(claim_file(run_dir).read_text())["slurm_step"] == "77.0"


def test_auto_reads_last_ckpt_through_the_resume_checks(tmp_path: Path, checkpoint: Path) -> None:
    assert read_resume("auto", tmp_path) is None  # nothing to resume: a fresh start
    last = runs.last_checkpoint(tmp_path)
    last.parent.mkdir()
    shutil.copy(checkpoint, last)
    path, restored = read_resume("auto", tmp_path)
    assert path == last and restored["global_step"] == 1
    last.write_bytes(checkpoint.read_bytes()[:100])  # a truncated last.ckpt is refused, as with `last`
    with pytest.raises(CheckpointMismatchError, match="expected a loadable epn-lightning checkpoint"):
        read_resume("auto", tmp_path)


@pytest.mark.slow
def test_a_preempted_sweep_job_is_requeued_and_resumes_from_its_last_ckpt(
    tmp_path: Path, shared_cache_dir: Path
) -> None:
    """submitit's local executor runs two identical jobs (they differ in wandb tags only) with
    ckpt_path=auto. At the start of its second epoch one job gets submitit's pre-emption signal
    (USR2), is requeued with the same overrides, resumes from its last.ckpt and ends with the
    weights, metrics.json and metrics.csv of the other, uninterrupted job."""
    flag = tmp_path / "hold"
    flag.touch()
    sweep = tmp_path / "sweep"
    command = [sys.executable, "-m", "epn_lightning.train", "--multirun", "hydra/launcher=submitit_local"]
    command += [
        f"hydra.sweep.dir={sweep}",
        f"paths.cache_dir={shared_cache_dir}",
        f"paths.log_dir={tmp_path}",
    ]
    command += [*TINY, "logger=csv", "model=epn_r", "seed=5", "trainer.max_epochs=2", "ckpt_path=auto"]
    command += ["tags=[a],[b]", "+callbacks.hold._target_=tests.cluster_probe.HoldAtSecondEpoch"]
    process = subprocess.Popen(
        [*command, f"+callbacks.hold.flag={flag}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    held = flag.with_suffix(".held")
    try:
        deadline = time.monotonic() + 300
        while not (held.exists() and held.read_text()) and process.poll() is None:
            assert time.monotonic() < deadline, "no job reached its second epoch"
            time.sleep(0.05)
        pid, job_dir = held.read_text().split(" ", 1)
        job = Path(job_dir)
        first = torch.load(runs.last_checkpoint(job), map_location="cpu", weights_only=True)
        assert first["epoch"] == 0 and not runs.metrics_path(job).exists()
        os.kill(int(pid), signal.SIGUSR2)
        time.sleep(0.5)
        flag.unlink()
        output, _ = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, output[-6000:]
    (other,) = {sweep / "0_epn_r", sweep / "1_epn_r"} - {job}
    log = (job / "train.log").read_text()
    assert "ckpt_path=auto: no " in log
    assert f"ckpt_path=auto: resuming from {runs.last_checkpoint(job)}" in log
    assert "resuming" not in (other / "train.log").read_text()
    submitit_logs = " ".join(p.read_text() for p in (sweep / ".submitit").rglob("*_log.*"))
    assert "this job is preempted" in submitit_logs and "Requeued job" in submitit_logs
    assert_same_metrics(read_metrics(job), read_metrics(other))
    resumed_val, uninterrupted_val = val_ade_by_epoch(job), val_ade_by_epoch(other)
    assert resumed_val.keys() == uninterrupted_val.keys() == {0, 1}  # the first attempt's row is kept
    for epoch, value in uninterrupted_val.items():
        assert resumed_val[epoch] == pytest.approx(value, rel=1e-5), epoch
    resumed, uninterrupted = (
        torch.load(runs.last_checkpoint(d), map_location="cpu", weights_only=True)["state_dict"]
        for d in (job, other)
    )
    assert resumed.keys() == uninterrupted.keys()
    for name, tensor in uninterrupted.items():
        assert torch.equal(resumed[name], tensor), name
