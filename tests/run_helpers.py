"""Helpers shared by the end-to-end tests: run the Hydra entry points as real subprocesses."""

import csv
import json
import struct
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    import lightning as L

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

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


def run_predict(run_dir: Path, checkpoint: Path, cache: Path, *overrides: str) -> subprocess.CompletedProcess:
    """`epn-predict` of `checkpoint` into `run_dir` with `overrides`; the result unchecked (the
    tests of refusals read its exit status and stderr)."""
    command = [
        sys.executable,
        "-m",
        "epn_lightning.predict_cli",
        f"ckpt_path={checkpoint}",
        f"paths.cache_dir={cache}",
        f"hydra.run.dir={run_dir}",
        *overrides,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """A CSV file's header and its rows as dicts."""
    with path.open(newline="") as file:
        reader = csv.DictReader(file)
        return list(reader.fieldnames or []), list(reader)


def read_metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


def assert_same_metrics(a: dict, b: dict, rel: float = 1e-5) -> None:
    """Equal protocol, k and sample count; every figure equal to float32 summation precision."""
    assert (a["protocol"], a["k"], a["samples"]) == (b["protocol"], b["k"], b["samples"])
    assert a["miss_rate"] == pytest.approx(b["miss_rate"], rel=rel)
    for quantity in ("rmse", "ade", "fde"):
        assert a[quantity].keys() == b[quantity].keys()
        for horizon, value in b[quantity].items():
            assert a[quantity][horizon] == pytest.approx(value, rel=rel), (quantity, horizon)


def png_size(path: Path) -> tuple[int, int]:
    header = path.read_bytes()[:24]
    assert header[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    return struct.unpack(">II", header[16:24])


HEAVY_PACKAGES = frozenset({"torch", "lightning", "torchmetrics", "wandb"})
"""What a console script's `--help` (and epn-report) must not import."""


def imported_modules(importtime_stderr: str) -> set[str]:
    """Module names of `python -X importtime` output: the last `|`-separated field of each line."""
    return {
        line.rsplit("|", 1)[-1].strip()
        for line in importtime_stderr.splitlines()
        if line.startswith("import time:") and "|" in line
    }


def heavy_imports(importtime_stderr: str) -> set[str]:
    """The modules of HEAVY_PACKAGES that `python -X importtime` output shows imported."""
    return {name for name in imported_modules(importtime_stderr) if name.split(".")[0] in HEAVY_PACKAGES}


def one_step_trainer() -> "L.Trainer":
    """A CPU Trainer for one training step, without logger, checkpoints, bar or summary
    (Lightning imported here: the subprocess helpers above do not need it)."""
    import lightning as L

    return L.Trainer(
        max_steps=1,
        limit_val_batches=0,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        accelerator="cpu",
    )
