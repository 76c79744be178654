"""`epn-report` reads metrics.json files: neither its --help nor a report imports torch or Lightning."""

import subprocess
import sys
from pathlib import Path

from epn_lightning.report.metrics_json import write_metrics_json
from tests.run_helpers import heavy_imports, imported_modules

H = ("1s", "2s", "3s", "4s", "5s")


def run_report(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "epn_lightning.report.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def forbidden_imports(result: subprocess.CompletedProcess[str]) -> set[str]:
    assert "epn_lightning.report.tables" in imported_modules(result.stderr)  # the parse found the lines
    return heavy_imports(result.stderr)


def test_help_imports_no_torch() -> None:
    result = run_report("--help")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "usage: epn-report" in result.stdout
    assert forbidden_imports(result) == set()


def metrics(model: str, protocol: str, rmse_5s: float) -> dict:
    values = {"rmse": [0.4, 0.8, 1.1, 1.6, rmse_5s], "ade": [0.1, 0.3, 0.4, 0.5, 0.7]}
    values["fde"] = [0.2, 0.5, 0.8, 1.0, 1.6]
    return {
        "protocol": protocol,
        "k": 6,
        "model": model,
        "dataset": "ngsim",
        **{q: dict(zip(H, v, strict=True)) for q, v in values.items()},
        "miss_rate": 0.1,
        "samples": 100,
    }


def test_report_on_a_sweep_imports_no_torch(tmp_path: Path) -> None:
    """Two methods with two seeds each: table4, seeds (Student-t intervals), paired and the figure."""
    jobs = [("epn", "best-of-6 (min ADE)"), ("epn_r", "best-of-6 (min ADE)")]
    for number, ((variant, protocol), seed) in enumerate((job, s) for job in jobs for s in (1, 2)):
        job = tmp_path / f"{number}_{variant}"
        (job / ".hydra").mkdir(parents=True)
        (job / ".hydra" / "config.yaml").write_text(f"seed: {seed}\nmodel:\n  variant: {variant}\n")
        (job / ".hydra" / "overrides.yaml").write_text("[]\n")
        write_metrics_json(job / "metrics.json", metrics(variant, protocol, 2.0 + seed + number))
    result = run_report(str(tmp_path))
    assert result.returncode == 0, result.stderr[-2000:]
    for name in ("table4.md", "seeds.md", "paired.md", "rmse_over_horizon.png"):
        assert (tmp_path / name).is_file(), name
    assert forbidden_imports(result) == set()
