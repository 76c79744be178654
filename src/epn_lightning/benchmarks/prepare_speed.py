"""`epn-bench prepare`: cold preprocessing, cached load and DataLoader throughput (figures printed).

Goals on a 2-core machine: cold < 30 s for ~1 M raw NGSIM rows, cached load < 3 s,
DataLoader >= 50,000 samples/s (batch 64).
"""

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from epn_lightning.data.datamodule import InMemoryDataModule, NGSIMDataModule, TrajectoryDataModule


def _simulated_ngsim(out: Path) -> Path | None:
    """Simulate the `ngsim-large` preset (~1 M rows) into `out`; None when SUMO is unavailable."""
    try:
        from epn_lightning.sim.simulate import PRESETS, simulate

        simulate(PRESETS["ngsim-large"], out, quiet=True)
    except (ImportError, FileNotFoundError, OSError, RuntimeError) as err:
        print(f"SUMO simulation unavailable ({err}); using a synthetic in-memory table", file=sys.stderr)
        return None
    return out


def _loader_rate(dm: TrajectoryDataModule, batches: int) -> float:
    """Samples per second of `batches` shuffled training batches."""
    loader = dm.train_dataloader()
    count, started = 0, time.perf_counter()
    while count < batches * dm.batch_size:
        for k, batch in enumerate(loader):
            count += batch.batch_size
            if k + 1 >= batches or count >= batches * dm.batch_size:
                break
    return count / (time.perf_counter() - started)


def run_prepare_benchmark(
    raw_root: Path | None = None,
    *,
    simulate: bool = True,
    batch_size: int = 64,
    batches: int = 2000,
    repeats: int = 3,
) -> dict[str, Any]:
    """Figures of the data pipeline on NGSIM-format files under `raw_root`.

    Without `raw_root`: simulate the ~1 M-row `ngsim-large` preset with SUMO when `simulate` and
    SUMO is available, else a SYNTHETIC canonical table (2000 vehicles x 15 min at 10 Hz; no
    file reading in the cold figure then).
    """
    with tempfile.TemporaryDirectory(prefix="epn-bench-prepare-") as tmp:
        tmp_path = Path(tmp)
        source = "ngsim files"
        if raw_root is None and simulate:
            raw_root = _simulated_ngsim(tmp_path / "raw")
            source = "simulated ngsim-large (SUMO)"

        def make() -> TrajectoryDataModule:
            if raw_root is not None:
                return NGSIMDataModule(
                    root=str(raw_root), cache_dir=str(tmp_path / "cache"), batch_size=batch_size
                )
            return InMemoryDataModule(recordings, cache_dir=str(tmp_path / "cache"), batch_size=batch_size)

        if raw_root is None:
            from epn_lightning.testing import synthetic_recording

            recordings = [synthetic_recording()]
            source = "synthetic canonical table"
        cold = make()
        started = time.perf_counter()
        summary = cold.build_cache()
        cold_s = time.perf_counter() - started
        warm = make()
        started = time.perf_counter()
        warm.setup("fit")
        load_s = time.perf_counter() - started
        rates = [_loader_rate(warm, batches) for _ in range(repeats)]
    raw_rows = summary.get("raw_rows")
    figures = {
        "source": source,
        "raw_rows": raw_rows,
        "rows_5hz": summary["rows"],
        "vehicles": summary["vehicles"],
        "samples": summary["samples"],
        "cold_prepare_s": round(cold_s, 3),
        "rows_5hz_per_s": round(summary["rows"] / cold_s),
        "cached_load_s": round(load_s, 3),
        "loader_samples_per_s": round(statistics.median(rates)),
        "loader_repeats": [round(r) for r in rates],
        "batch_size": batch_size,
        "batches": batches,
    }
    if raw_rows is not None:
        figures["raw_rows_per_s"] = round(raw_rows / cold_s)
    return figures


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("raw_root", type=Path, nargs="?", default=None, help="NGSIM-format directory")
    parser.add_argument("--no-simulate", action="store_true", help="use the synthetic table, not SUMO")
    parser.add_argument("--batches", type=int, default=2000)
    args = parser.parse_args(argv)
    figures = run_prepare_benchmark(args.raw_root, simulate=not args.no_simulate, batches=args.batches)
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
