"""`epn-bench startup`: wall time of every console script's `--help`, and of `epn-report` on a
sweep, each run as a user runs it (a fresh process through the installed console script)."""

import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

CONSOLE_SCRIPTS: tuple[str, ...] = (
    "epn-prepare",
    "epn-train",
    "epn-eval",
    "epn-predict",
    "epn-export",
    "epn-bench",
    "epn-report",
)
"""The console scripts of pyproject.toml's [project.scripts]."""

REPORT_SWEEP_MODELS = "constant_velocity,lane_keeping"
"""The variants of the sweep `epn-report` is timed on when no sweep is given (no training)."""


def script_path(name: str) -> str:
    """The console script beside this interpreter (the project's venv), else the one on PATH."""
    beside = Path(sys.executable).with_name(name)
    if beside.exists():
        return str(beside)
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"console script {name} is not installed (pip install -e .)")
    return found


def wall_seconds(command: Sequence[str], repeats: int, cwd: Path) -> list[float]:
    """Wall-clock seconds of `repeats` runs of `command`; a run that fails raises with its stderr."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = subprocess.run(list(command), capture_output=True, text=True, cwd=cwd)
        times.append(time.perf_counter() - start)
        if result.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} exited {result.returncode}:\n{result.stderr[-2000:]}")
    return times


def summary(times: list[float]) -> dict[str, float | int]:
    return {"median_s": round(statistics.median(times), 3), "min_s": round(min(times), 3), "runs": len(times)}


def build_sweep(root: Path) -> Path:
    """A two-job `epn-train --multirun` of rules (no training) on the bundled sample, in `root`."""
    sweep = root / "sweep"
    command = [
        script_path("epn-train"),
        "--multirun",
        f"model={REPORT_SWEEP_MODELS}",
        "debug=fast",
        "logger=csv",
        f"hydra.sweep.dir={sweep}",
        f"paths.log_dir={root / 'logs'}",
        f"paths.cache_dir={root / 'cache'}",
    ]
    result = subprocess.run(command, capture_output=True, text=True, cwd=root)
    if result.returncode != 0:
        raise RuntimeError(f"building the sweep failed:\n{result.stderr[-3000:]}")
    return sweep


def run_startup_benchmark(repeats: int = 5, sweep: Path | None = None) -> dict[str, Any]:
    """Median and best wall time of each `--help`, and of `epn-report SWEEP` (`sweep`, or a
    two-job sweep of rules built first), over `repeats` runs each, from an empty directory."""
    figures: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="epn-bench-startup-") as tmp:
        cwd = Path(tmp)
        for name in CONSOLE_SCRIPTS:
            print(f"startup: {name} --help x{repeats}", file=sys.stderr, flush=True)
            figures[f"{name} --help"] = summary(wall_seconds([script_path(name), "--help"], repeats, cwd))
        if sweep is None:
            print(
                f"startup: building a sweep of {REPORT_SWEEP_MODELS} to report on",
                file=sys.stderr,
                flush=True,
            )
            sweep = build_sweep(cwd)
        print(f"startup: epn-report {sweep} x{repeats}", file=sys.stderr, flush=True)
        figures["epn-report SWEEP"] = summary(
            wall_seconds([script_path("epn-report"), str(sweep)], repeats, cwd)
        )
    return figures
