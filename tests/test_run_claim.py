"""Run and sweep directories two processes cannot share (run_claim.py), checked in-process: an
flock taken through another open file of the claim stands in for another process."""

import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from epn_lightning.run_claim import (
    RunClaimCallback,
    RunDirectoryError,
    claim_directory,
    claim_file,
    earlier_records,
    release,
)
from tests.test_configs import compose_train


@pytest.fixture
def run_dir(tmp_path: Path) -> Iterator[Path]:
    path = tmp_path / "run"
    yield path
    release(path)


def finished_run(path: Path) -> Path:
    (path / ".hydra").mkdir(parents=True)
    (path / "checkpoints").mkdir()
    (path / "checkpoints" / "last.ckpt").write_bytes(b"x")
    (path / "metrics.json").write_text("{}")
    return path


def test_earlier_records_name_the_telling_files_first(run_dir: Path) -> None:
    assert earlier_records(run_dir) == []
    run_dir.mkdir()
    assert earlier_records(run_dir) == []
    (run_dir / "error.txt").write_text("Traceback ...")
    (run_dir / ".hydra").mkdir()
    (run_dir / "train.log").write_text("")
    assert earlier_records(run_dir) == []  # a failed attempt: the next one replaces it
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "last.ckpt").write_bytes(b"x")
    assert earlier_records(run_dir)[0] == "checkpoints/"  # a failed run to resume, not to replace
    (run_dir / "metrics.json").write_text("{}")
    assert earlier_records(run_dir)[:3] == ["metrics.json", "checkpoints/", ".hydra/"]


def test_a_directory_with_another_runs_files_is_refused_unless_resumed_or_overwritten(run_dir: Path) -> None:
    finished_run(run_dir)
    with pytest.raises(RunDirectoryError) as refused:
        claim_directory(run_dir, "run", resuming=False, overwrite=False)
    assert str(refused.value) == (
        f"{run_dir}: expected a new or empty run directory, found the files of another run "
        "(metrics.json, checkpoints/, .hydra/)"
    )
    assert "ckpt_path=last" in (refused.value.hint or "")
    claim_directory(run_dir, "run", resuming=True, overwrite=False)
    release(run_dir)
    claim_directory(run_dir, "run", resuming=False, overwrite=True)


def test_a_directory_another_process_holds_is_refused(run_dir: Path) -> None:
    run_dir.mkdir()
    other = os.open(claim_file(run_dir), os.O_RDWR | os.O_CREAT)  # another process's claim
    fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        for resuming in (False, True):  # not even a resume may share it
            with pytest.raises(RunDirectoryError, match="expected a run directory no other process is using"):
                claim_directory(run_dir, "run", resuming=resuming, overwrite=True)
    finally:
        os.close(other)
    claim_directory(run_dir, "run", resuming=False, overwrite=False)  # free again, and empty
    second = os.open(claim_file(run_dir), os.O_RDWR)
    try:
        with pytest.raises(BlockingIOError):  # held until release (or the process's end)
            fcntl.flock(second, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(second)


def test_the_callback_refuses_a_sweep_directory_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    sweep = tmp_path / "sweep"
    (sweep / "0_epn").mkdir(parents=True)
    (sweep / "multirun.yaml").write_text("")
    config = OmegaConf.create({"ckpt_path": None, "hydra": {"sweep": {"dir": str(sweep)}}})
    for name in ("LOCAL_RANK", "RANK", "NODE_RANK", "SLURM_PROCID"):
        monkeypatch.delenv(name, raising=False)
    with pytest.raises(SystemExit) as exited:
        RunClaimCallback().on_multirun_start(config)
    assert exited.value.code == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == (
        f"epn-train: error: {sweep}: expected a new or empty sweep directory, "
        "found the files of another run (0_epn/, multirun.yaml)"
    )
    monkeypatch.setenv("LOCAL_RANK", "1")  # a DDP child of a run: rank 0 holds the directory
    RunClaimCallback().on_multirun_start(config)


def test_default_directories_are_unique_per_process() -> None:
    from hydra.core.hydra_config import HydraConfig

    cfg = compose_train([])
    HydraConfig.instance().set_config(cfg)
    suffix = f"_{os.getpid()}"
    assert str(cfg.hydra.run.dir).endswith(suffix) and str(cfg.hydra.sweep.dir).endswith(suffix)
    assert cfg.overwrite_run_dir is False
    assert "run_claim" in cfg.hydra.callbacks
