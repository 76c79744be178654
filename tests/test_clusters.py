"""ckpt_path=auto: resume from the run directory's last.ckpt if there is one, else start fresh;
a directory holding another run's files but no last.ckpt is still refused."""

import shutil
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from epn_lightning import runs
from epn_lightning.checkpoints import CheckpointMismatchError
from epn_lightning.run_claim import RunClaimCallback
from epn_lightning.train import read_resume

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
