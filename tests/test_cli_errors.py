"""Errors at the door: each console script refuses bad input with one block naming the file,
no traceback, exit status 2; HYDRA_FULL_ERROR=1 / EPN_DEBUG=1 bring the traceback back."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from epn_lightning.checkpoints import CheckpointMismatchError
from epn_lightning.errors import (
    USAGE_EXIT_STATUS,
    ConfigValueError,
    InputFileError,
    as_user_error,
    format_error,
    reports_user_errors,
)
from epn_lightning.train import resume_path
from tests.test_bad_input import ngsim_line, write_highd, write_ngsim

BIN = Path(sys.executable).parent


def run_script(name: str, *args: str, env: dict[str, str] | None = None, cwd: Path | None = None):
    """Run the installed console script `name` (falls back to `python -m` without one)."""
    modules = {
        "epn-prepare": "epn_lightning.prepare",
        "epn-train": "epn_lightning.train",
        "epn-eval": "epn_lightning.evaluate",
        "epn-report": "epn_lightning.report.cli",
        "epn-bench": "epn_lightning.bench",
    }
    script = BIN / name
    command = [str(script)] if script.exists() else [sys.executable, "-m", modules[name]]
    environment = {k: v for k, v in os.environ.items() if k not in ("HYDRA_FULL_ERROR", "EPN_DEBUG")}
    environment.update(env or {})
    return subprocess.run(
        [*command, *args], capture_output=True, text=True, timeout=300, env=environment, cwd=cwd
    )


def assert_refused(result: subprocess.CompletedProcess, prog: str, *parts: str) -> str:
    assert result.returncode == USAGE_EXIT_STATUS, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith(f"{prog}: error: ")]
    assert len(lines) == 1, result.stderr[-3000:]
    for part in parts:
        assert part in lines[0], (part, lines[0])
    return lines[0]


def prepare(
    tmp_path: Path, *overrides: str, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    return run_script(
        "epn-prepare",
        f"paths.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={tmp_path / 'run'}",
        *overrides,
        env=env,
    )


def test_prepare_malformed_ngsim_line_is_one_block(tmp_path: Path) -> None:
    short = " ".join(ngsim_line(1, 2).split()[:17])
    path = write_ngsim(tmp_path, [ngsim_line(1, 1), short, ngsim_line(1, 3)])
    result = prepare(tmp_path, "data=ngsim", f"data.root={path}")
    line = assert_refused(
        result, "epn-prepare", str(path), "line 2", "column Time_Headway", "expected 18 fields"
    )
    assert line.endswith("found '17 fields'")
    debug = prepare(tmp_path, "data=ngsim", f"data.root={path}", env={"HYDRA_FULL_ERROR": "1"})
    assert debug.returncode != 0 and "Traceback" in debug.stderr and "DataFormatError" in debug.stderr


def test_prepare_highd_frame_rate_not_a_multiple_names_the_meta_file(tmp_path: Path) -> None:
    tracks = [
        ",".join(
            [str(f), "1", "10.0", "14.0", "4.0", "2.0", "25.0", "0.0", "0.1", "0.0"] + ["0"] * 14 + ["5"]
        )
        for f in (1, 2, 3)
    ]
    paths = write_highd(tmp_path, tracks, rate="12")
    result = prepare(tmp_path, "data=highd", f"data.root={tmp_path}")
    assert_refused(
        result, "epn-prepare", str(paths[2]), "line 2", "column frameRate", "multiple of", "found '12"
    )


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a chmod-000 file")
def test_prepare_unreadable_file_names_it(tmp_path: Path) -> None:
    path = write_ngsim(tmp_path, [ngsim_line(1, f) for f in range(1, 4)])
    path.chmod(0)
    try:
        result = prepare(tmp_path, "data=ngsim", f"data.root={path}")
    finally:
        path.chmod(0o644)
    assert_refused(result, "epn-prepare", str(path), "expected a readable file", "permission denied")


def test_prepare_root_at_a_readme_names_it(tmp_path: Path) -> None:
    readme = tmp_path / "README.txt"
    readme.write_text("NGSIM US-101 trajectories, downloaded 2024.\nSee the data dictionary.\n")
    result = prepare(tmp_path, "data=ngsim", f"data.root={readme}")
    assert_refused(result, "epn-prepare", str(readme), "line 1")


def test_prepare_bad_config_value_is_named(tmp_path: Path) -> None:
    result = prepare(tmp_path, "data.preprocess.kinematics=fancy")
    assert_refused(
        result, "epn-prepare", "config data.preprocess.kinematics", "'raw' or 'smoothed'", "'fancy'"
    )


def test_train_resume_from_truncated_checkpoint_names_it(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    good = tmp_path / "good.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(1000)}, "hyper_parameters": {"variant": "epn"}}, good)
    last = run_dir / "checkpoints" / "last.ckpt"
    last.write_bytes(good.read_bytes()[:300])
    result = run_script(
        "epn-train",
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={tmp_path / 'cache'}",
        "logger=csv",
        "ckpt_path=last",
    )
    assert_refused(result, "epn-train", str(last), "a loadable epn-lightning checkpoint")
    assert "epn-train: hint: a truncated file" in result.stderr
    assert str(last) in (run_dir / "error.txt").read_text()


def test_eval_missing_checkpoint_names_it(tmp_path: Path) -> None:
    result = run_script(
        "epn-eval", f"hydra.run.dir={tmp_path / 'eval'}", f"ckpt_path={tmp_path / 'nope.ckpt'}", cwd=tmp_path
    )
    assert_refused(result, "epn-eval", str(tmp_path / "nope.ckpt"), "no such file")
    result = run_script("epn-eval", f"hydra.run.dir={tmp_path / 'eval'}", "ckpt_path=last", cwd=tmp_path)
    assert_refused(result, "epn-eval", str(tmp_path / "checkpoints" / "last.ckpt"), "ckpt_path=last")


def test_report_and_bench_refuse_in_one_block(tmp_path: Path) -> None:
    assert_refused(run_script("epn-report", str(tmp_path / "absent")), "epn-report", str(tmp_path / "absent"))
    bad = tmp_path / "bad.txt"
    bad.write_text("not ngsim\n")
    result = run_script("epn-bench", "prepare", "--raw-root", str(bad))
    assert_refused(result, "epn-bench", str(bad))


def test_decorator_keeps_programming_errors_and_formats_hints(capsys: pytest.CaptureFixture[str]) -> None:
    @reports_user_errors("epn-x")
    def broken() -> None:
        raise KeyError("a bug")

    with pytest.raises(KeyError):
        broken()

    error = ConfigValueError("data.batch_size", "a positive integer", 0, hint="use 64")
    assert format_error("epn-x", error) == (
        "epn-x: error: config data.batch_size: expected a positive integer, found 0\nepn-x: hint: use 64"
    )

    @reports_user_errors("epn-x")
    def refuses() -> None:
        raise error

    with pytest.raises(SystemExit) as exit_info:
        refuses()
    assert exit_info.value.code == USAGE_EXIT_STATUS
    assert capsys.readouterr().err == format_error("epn-x", error) + "\n"


@pytest.mark.parametrize(
    ("variable", "value", "raised"), [("EPN_DEBUG", "1", True), ("EPN_DEBUG", "0", False)]
)
def test_debug_variable_brings_the_traceback_back(
    monkeypatch: pytest.MonkeyPatch, variable: str, value: str, raised: bool
) -> None:
    monkeypatch.delenv("HYDRA_FULL_ERROR", raising=False)
    monkeypatch.setenv(variable, value)

    @reports_user_errors("epn-x")
    def refuses() -> None:
        raise ConfigValueError("seed", "an integer", "x")

    with pytest.raises(ConfigValueError if raised else SystemExit):
        refuses()


def test_os_errors_naming_a_file_are_user_errors() -> None:
    error = as_user_error(PermissionError(13, "Permission denied", "/data/ngsim/traj.txt"))
    assert isinstance(error, InputFileError)
    assert str(error) == "/data/ngsim/traj.txt: expected a readable file, found permission denied"
    assert as_user_error(OSError("no file named")) is None
    assert as_user_error(ValueError("a bug")) is None


def tiny_ngsim(tmp_path: Path) -> Path:
    """Four vehicles for 4 s each: no 8-s window, so no sample at all."""
    folder = tmp_path / "tiny"
    folder.mkdir()
    lines = [ngsim_line(v, f, Local_Y=str(100.0 + 60 * v + 3 * f)) for v in range(1, 5) for f in range(1, 41)]
    write_ngsim(folder, lines)
    return folder


def test_prepare_refuses_a_recording_without_samples(tmp_path: Path) -> None:
    root = tiny_ngsim(tmp_path)
    result = prepare(tmp_path, "data=ngsim", f"data.root={root}")
    assert_refused(
        result, "epn-prepare", str(root), "expected samples in the train, val, test splits", "train 0"
    )
    assert "epn-prepare: hint: more recordings or vehicles are needed" in result.stderr
    assert (tmp_path / "cache" / "prepare_summary.json").is_file()  # written first: it shows what was found


def test_train_checks_the_splits_before_the_first_step(tmp_path: Path) -> None:
    root = tiny_ngsim(tmp_path)
    run_dir = tmp_path / "run"
    result = run_script(
        "epn-train",
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={tmp_path / 'cache'}",
        "data=ngsim",
        f"data.root={root}",
        "logger=csv",
        "model=epn_r",
    )
    assert_refused(result, "epn-train", str(root), "expected samples in the train, val, test splits")
    assert not (run_dir / "checkpoints").exists() and not (run_dir / "csv" / "metrics.csv").exists()


class _Payload:
    """Pickles to a call that creates `marker`: what a malicious checkpoint would run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (Path.touch, (self.marker,))


def test_resume_never_unpickles_code(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.ckpt"
    torch.save({"hyper_parameters": {"variant": "epn"}, "state_dict": {}, "x": _Payload(marker)}, evil)
    with pytest.raises(
        CheckpointMismatchError, match="evil.ckpt: expected a loadable epn-lightning checkpoint"
    ):
        resume_path(str(evil), tmp_path)
    assert not marker.exists()


def test_train_bad_model_setting_is_a_config_error(tmp_path: Path) -> None:
    result = run_script(
        "epn-train",
        f"hydra.run.dir={tmp_path / 'run'}",
        f"paths.cache_dir={tmp_path / 'cache'}",
        "logger=csv",
        "+model.net.decoder=7",
    )
    assert_refused(
        result, "epn-train", "config model: expected settings", "unknown model.net settings ['decoder']"
    )


def test_train_refused_setting_is_recorded_in_the_run_directory(tmp_path: Path) -> None:
    """A value the schema refuses stops the run before anything is read, and the run directory
    Hydra already made says why (error.txt), as for a run that fails later."""
    run_dir = tmp_path / "run"
    result = run_script(
        "epn-train",
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={tmp_path / 'cache'}",
        "logger=csv",
        "model.recon_weight=-1",
    )
    assert_refused(result, "epn-train", "config model.recon_weight: expected a loss weight >= 0, found -1.0")
    assert "model.recon_weight" in (run_dir / "error.txt").read_text()
    assert not (tmp_path / "cache").exists()
