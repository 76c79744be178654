"""`epn-bench prepare|train|infer|all`: speed and memory figures, printed (never asserted)."""

import argparse
import json
from pathlib import Path

from epn_lightning.errors import reports_user_errors


@reports_user_errors("epn-bench")
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="epn-bench", description=__doc__)
    parser.add_argument("what", choices=["prepare", "train", "infer", "all"], nargs="?", default="all")
    parser.add_argument(
        "--raw-root",
        type=Path,
        default=None,
        help="prepare: an NGSIM-format directory (default: simulate an NGSIM-size recording with SUMO)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    figures: dict[str, object] = {}
    if args.what in ("prepare", "all"):
        from epn_lightning.benchmarks.prepare import run_prepare_benchmark

        figures["prepare"] = run_prepare_benchmark(args.raw_root)
    if args.what in ("train", "all"):
        from epn_lightning.benchmarks.model import run_train_benchmark

        figures["train"] = run_train_benchmark()
    if args.what in ("infer", "all"):
        from epn_lightning.benchmarks.model import run_infer_benchmark

        figures["infer"] = run_infer_benchmark()
    text = json.dumps(figures, indent=2, default=str)
    print(text)
    if args.json is not None:
        args.json.write_text(text)


if __name__ == "__main__":
    main()
