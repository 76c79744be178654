"""A refused `epn-train`, `epn-eval` or `epn-prepare`, run as a user runs it (default run
directory, wandb on), leaves no dated run directory and starts no wandb run: its records are set
aside in `<log_dir>/refused/`."""

from pathlib import Path

import pytest
import torch

from epn_lightning.refused import REFUSED_DIR, attempt_only, set_aside
from tests.test_cli_errors import assert_refused, run_script

REFUSALS = {
    "gpu_without_gpu": (
        ["trainer=gpu"],
        "config trainer.accelerator: expected an accelerator this machine has",
    ),
    "missing_root": (["data.root=/nonexistent/highd"], "/nonexistent/highd"),
}


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_a_refused_run_leaves_no_run_directory_and_no_wandb_run(tmp_path: Path, case: str) -> None:
    if case == "gpu_without_gpu" and torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    overrides, expected = REFUSALS[case]
    logs = tmp_path / "outputs"
    result = run_script(
        "epn-train",
        f"paths.log_dir={logs}",
        f"paths.cache_dir={tmp_path / 'cache'}",
        *overrides,
        cwd=tmp_path,
    )
    assert_refused(result, "epn-train", expected)
    assert not (logs / "train").exists() or not any((logs / "train").rglob(".hydra"))
    assert not list(tmp_path.rglob("offline-run-*")) and not list(tmp_path.rglob("wandb"))
    (refused,) = (logs / REFUSED_DIR).iterdir()
    assert refused.name.startswith("train_")
    assert expected.split(": expected")[0].removeprefix("config ") in (refused / "error.txt").read_text()
    assert (refused / ".hydra" / "config.yaml").is_file()


@pytest.mark.parametrize(
    ("prog", "task", "overrides", "expected"),
    [
        ("epn-eval", "eval", ["ckpt_path=missing.ckpt", "logger=default"], "missing.ckpt"),
        ("epn-eval", "eval", [], "config ckpt_path: expected a value (this command needs ckpt_path=...)"),
        ("epn-prepare", "prepare", ["data.root=/nonexistent/ngsim", "data=ngsim"], "/nonexistent/ngsim"),
    ],
    ids=["eval", "eval_without_ckpt_path", "prepare"],
)
def test_other_commands_set_a_refused_run_aside(
    tmp_path: Path, prog: str, task: str, overrides: list[str], expected: str
) -> None:
    logs = tmp_path / "outputs"
    result = run_script(
        prog, f"paths.log_dir={logs}", f"paths.cache_dir={tmp_path / 'cache'}", *overrides, cwd=tmp_path
    )
    assert_refused(result, prog, expected)
    assert not (logs / task).exists()
    assert not list(tmp_path.rglob("offline-run-*"))
    (refused,) = (logs / REFUSED_DIR).iterdir()
    assert refused.name.startswith(f"{task}_")
    assert f"{prog}: error: " in (refused / "error.txt").read_text()


def test_only_an_attempts_records_are_set_aside(tmp_path: Path) -> None:
    attempt = tmp_path / "2026-12-20_01-00-00_7"
    (attempt / ".hydra").mkdir(parents=True)
    (attempt / "csv").mkdir()
    (attempt / "error.txt").write_text("refused")
    (attempt / "train.log").write_text("")
    assert attempt_only(attempt, "train")
    moved = set_aside(attempt, tmp_path / "logs", "train", "train")
    assert moved == tmp_path / "logs" / REFUSED_DIR / "train_2026-12-20_01-00-00_7"
    assert (moved / "error.txt").read_text() == "refused" and not attempt.exists()
    finished = tmp_path / "finished"
    (finished / "checkpoints").mkdir(parents=True)
    (finished / "checkpoints" / "last.ckpt").write_bytes(b"x")
    assert not attempt_only(finished, "train")
    assert set_aside(finished, tmp_path / "logs", "train", "train") is None and finished.is_dir()
    (attempt / ".hydra").mkdir(parents=True)  # the same name again: a free name beside the first
    assert set_aside(attempt, tmp_path / "logs", "train", "train").name.endswith("_7_1")


def test_epn_export_without_ckpt_path_is_one_line_and_writes_nothing(tmp_path: Path) -> None:
    result = run_script("epn-export", "out=x.pt2", cwd=tmp_path)
    assert_refused(result, "epn-export", "config ckpt_path: expected a value")
    assert list(tmp_path.iterdir()) == []
