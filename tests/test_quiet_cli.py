"""Console scripts that speak once: warnings without source paths, no third-party warnings or
tips, summaries as tables, run directories named by the checkpoint's variant (debug runs apart),
progress of epn-prepare and epn-bench, and `make clean` that keeps outputs/."""

import io
import json
import os
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from epn_lightning import bench, quiet
from epn_lightning.benchmarks import prepare_speed, whatif
from epn_lightning.data.datamodule import HighDDataModule
from epn_lightning.data.rawio import reporting_files
from epn_lightning.plans import write_plans_csv
from epn_lightning.prepare import prepare

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PYTHON_WARNING = re.compile(r"^\S+\.py:\d+: ", re.MULTILINE)
"""A warning as Python (`path.py:LINE: Category: message`) or Lightning (`path.py:LINE: message`)
formats it: what the scripts never print."""


def console(prog: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The installed console script `prog`, from `cwd`, without EPN_ROOT or debug variables."""
    drop = ("EPN_ROOT", "HYDRA_FULL_ERROR", "EPN_DEBUG")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    return subprocess.run(
        [str(BIN / prog), *args], capture_output=True, text=True, timeout=600, cwd=cwd, env=env
    )


def only_run_dir(parent: Path) -> Path:
    (run_dir,) = parent.iterdir()
    return run_dir


def test_own_warnings_lose_their_path_and_others_keep_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """The project's warnings print as one `prog: warning:` line; any other goes to the
    showwarning that was there before (Python's, with its source)."""
    passed_on: list[tuple[str, str]] = []
    monkeypatch.setattr(warnings, "showwarning", lambda m, c, f, *rest: passed_on.append((str(m), f)))
    with warnings.catch_warnings():
        quiet.setup_console("epn-predict")
        assert warnings.showwarning is quiet.show_warning
        own = io.StringIO()
        inside = str(quiet.PACKAGE_DIR / "predict_cli.py")
        quiet.show_warning(
            UserWarning("plan 'brake' is outside every target's grid"), UserWarning, inside, 1, own
        )
        quiet.show_warning(UserWarning("a library's"), UserWarning, "/elsewhere/lib.py", 7)
    assert own.getvalue() == "epn-predict: warning: plan 'brake' is outside every target's grid\n"
    assert passed_on == [("a library's", "/elsewhere/lib.py")]


def test_epn_eval_names_its_run_by_the_checkpoint_and_logs_tables(
    tmp_path: Path, checkpoint: Path, shared_cache_dir: Path
) -> None:
    """A default `epn-eval ... debug=fast` from a fresh directory: the run lands in
    outputs/debug/eval/highd/epn/<date_time>_<pid>, the log shows the RMSE and ADE/FDE tables, not
    the payload, epn-train's TQDM progress bar, and nothing but the project's own one-line warnings."""
    result = console(
        "epn-eval",
        f"ckpt_path={checkpoint}",
        f"paths.cache_dir={shared_cache_dir}",
        "debug=fast",
        cwd=tmp_path,
    )
    said = result.stdout + result.stderr
    assert result.returncode == 0, said[-4000:]
    assert not (tmp_path / "outputs" / "eval").exists()
    run_dir = only_run_dir(tmp_path / "outputs" / "debug" / "eval" / "highd" / "epn")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["samples"] == 2 * 64  # debug=fast: two test batches
    assert f"| 5s | {metrics['rmse']['5s']:.2f} |" in said
    assert f"| 5s | {metrics['ade']['5s']:.2f}/{metrics['fde']['5s']:.2f} |" in said
    assert max(len(line) for line in said.splitlines()) < 400  # no metrics.json on one line
    assert "epn-eval: warning: evaluating on other data than trained on: " in result.stderr
    assert not PYTHON_WARNING.search(said), PYTHON_WARNING.findall(said)
    assert "Tip:" not in said and "LeafSpec" not in said
    assert "Testing DataLoader 0: 100%|" in said and "━" not in said  # epn-train's TQDM bar, not Rich


def test_epn_predict_warns_in_one_line_and_names_its_run(
    tmp_path: Path, checkpoint: Path, shared_cache_dir: Path
) -> None:
    far = tmp_path / "far.csv"
    write_plans_csv(far, {"far": np.stack([np.full(25, 300.0), np.full(25, -900.0)], -1)})
    result = console(
        "epn-predict",
        f"ckpt_path={checkpoint}",
        f"paths.cache_dir={shared_cache_dir}",
        "plans=[recorded]",
        f"plans_csv={far}",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    assert "epn-predict: warning: plan 'far' is outside every target's grid from step 1" in result.stderr
    assert not PYTHON_WARNING.search(result.stdout + result.stderr)
    run_dir = only_run_dir(tmp_path / "outputs" / "predict" / "highd" / "epn")
    assert (run_dir / "summary.json").is_file()


def test_epn_prepare_counts_bytes_and_rows(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    datamodule = HighDDataModule(cache_dir=str(tmp_path))
    reported: list[tuple[list[Path], int]] = []
    with reporting_files(lambda paths, rows: reported.append((list(paths), rows))):
        datamodule.read_recordings(datamodule.input_files())
    assert sorted(p for paths, _ in reported for p in paths) == sorted(datamodule.input_files())
    summary = prepare(datamodule)
    assert sum(rows for _, rows in reported) == summary["raw_rows"]
    bars = capsys.readouterr().err
    assert re.search(rf"reading: 100%.*{summary['raw_rows']:,} rows", bars), bars[-2000:]
    assert re.search(r"samples: 100%.*rows/s", bars), bars[-2000:]
    prepare(HighDDataModule(cache_dir=str(tmp_path)))  # a cache hit reads nothing
    assert "reading" not in capsys.readouterr().err


def test_epn_bench_all_skips_the_simulation_and_passes_iterations(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    calls: dict[str, dict] = {}

    def fake(name: str):
        def run(*args, **kwargs) -> dict:
            calls[name] = {"args": args, **kwargs}
            return {}

        return run

    monkeypatch.setattr(prepare_speed, "run_prepare_benchmark", fake("prepare"))
    monkeypatch.setattr(whatif, "run_whatif_benchmark", fake("whatif"))
    monkeypatch.setattr("epn_lightning.benchmarks.model.bundled_batch", lambda name: None)
    monkeypatch.setattr("epn_lightning.benchmarks.model.run_train_benchmark", fake("train"))
    monkeypatch.setattr("epn_lightning.benchmarks.model.run_infer_benchmark", fake("infer"))
    monkeypatch.setattr("epn_lightning.benchmarks.fit.run_fit_benchmark", fake("fit"))
    bench.main(["--iterations", "4"])
    assert calls["prepare"]["simulate"] is False
    assert calls["whatif"]["iterations"] == calls["infer"]["iterations"] == 4
    bench.main(["prepare"])
    assert calls["prepare"]["simulate"] is True
    capsys.readouterr()
    with pytest.raises(SystemExit):
        bench.main(["whatif", "--iterations", "0"])
    assert "expected an integer >= 1" in capsys.readouterr().err
    calls.clear()
    with pytest.raises(SystemExit):  # refused before any measurement runs
        bench.main(["all", "--batches", "5"])
    assert "--batches must exceed the 5 warm-up batches, found 5" in capsys.readouterr().err
    assert not calls


def test_whatif_prints_a_line_per_measurement(capsys: pytest.CaptureFixture[str]) -> None:
    whatif.run_whatif_benchmark(device="cpu", iterations=1, warmup=0, plan_counts=(1, 2))
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 * len(whatif.PATHS)
    assert lines[0].startswith("whatif 1/8: 1 plans, shared, 0 + 1 calls (")
    assert lines[-1].startswith("whatif 8/8: 2 plans, naive_unshared")


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_clean_keeps_outputs_and_clean_outputs_asks(tmp_path: Path) -> None:
    shutil.copy(REPO / "Makefile", tmp_path / "Makefile")
    (tmp_path / "outputs" / "train").mkdir(parents=True)

    def make(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["make", "--no-print-directory", *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            stdin=subprocess.DEVNULL,
            timeout=60,
        )

    dry = make("-n", "clean")
    assert dry.returncode == 0 and "rm -rf" in dry.stdout and "outputs" not in dry.stdout
    refused = make("clean-outputs")
    assert refused.returncode != 0 and "CONFIRM=yes" in refused.stdout
    assert (tmp_path / "outputs" / "train").is_dir()
    assert make("clean-outputs", "CONFIRM=yes").returncode == 0
    assert not (tmp_path / "outputs").exists()


def test_a_default_epn_train_prints_no_third_party_warning(tmp_path: Path, shared_cache_dir: Path) -> None:
    """`epn-train debug=fast` from a fresh directory, wandb on: no warning in Python's or
    Lightning's format, no Lightning tip, no wandb image warning, no line printed twice by
    Lightning's own handler."""
    result = console("epn-train", "debug=fast", f"paths.cache_dir={shared_cache_dir}", cwd=tmp_path)
    said = result.stdout + result.stderr
    assert result.returncode == 0, said[-4000:]
    assert not PYTHON_WARNING.search(said) and "Tip:" not in said and "Images sizes" not in said, said[-4000:]
    assert not re.search(r"^INFO: ", result.stderr, re.MULTILINE)
