"""`epn-bench prepare|train|infer|fit|profile|whatif|startup|all`: speed and memory figures,
printed (never asserted).

train / infer: float32 and bfloat16 autocast, on a synthetic 15-neighbour batch and on a real
batch of the bundled NGSIM-format sample. fit: a real `trainer.fit` on the bundled highD-format
sample. profile: the top operators of one training step and one inference call. whatif: one
scene under P = 1, 16, 64 candidate plans, the shared Predictor path against the naive forward.
startup: every console script's `--help` and `epn-report SWEEP`, wall time (not part of `all`).
prepare: cold preprocessing, cached load and loader throughput on NGSIM-format files (--raw-root),
else on an NGSIM-size recording that SUMO simulates first (about 3 minutes); `all` runs it on
--raw-root when given, else on a synthetic in-memory table, never the simulation.
"""

import argparse
import json
from pathlib import Path
from typing import Any

import yaml

from epn_lightning.benchmarks import PRECISIONS
from epn_lightning.errors import reports_user_errors
from epn_lightning.quiet import setup_console


def net_setting(text: str) -> tuple[str, Any]:
    """An argparse type: `KEY=VALUE`, a `model.net` setting, the value read as YAML (true, 7.5, both)."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (a model.net setting), found {text!r}")
    return key, yaml.safe_load(value)


def positive(text: str) -> int:
    """An argparse type: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, found {value}")
    return value


@reports_user_errors("epn-bench")
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="epn-bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "what",
        choices=["prepare", "train", "infer", "fit", "profile", "whatif", "startup", "all"],
        nargs="?",
        default="all",
        help="what to measure (default all: prepare without the SUMO simulation, train, infer, fit, whatif)",
    )
    parser.add_argument(
        "--raw-root",
        type=Path,
        default=None,
        help="prepare: an NGSIM-format directory (default: `prepare` simulates an NGSIM-size recording "
        "with SUMO, about 3 min; `all` uses a synthetic in-memory table instead)",
    )
    parser.add_argument("--variant", default="epn", help="model variant (default: epn)")
    parser.add_argument(
        "--net",
        type=net_setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a model.net setting on the variant's defaults, e.g. plan_conditioning=time_causal "
        "(repeatable; train, infer, fit, profile, whatif)",
    )
    parser.add_argument(
        "--precision",
        choices=[*PRECISIONS, "both"],
        default="both",
        help="train/infer/fit/profile: float32 (32), bfloat16 autocast (bf16) or both (default; profile: 32)",
    )
    parser.add_argument("--batches", type=int, default=60, help="fit: training batches per run (default 60)")
    parser.add_argument(
        "--profile",
        action="store_true",
        help="fit: also split each batch at Lightning's hooks (forward and loss, backward, optimiser, "
        "between batches) and time the loader alone",
    )
    parser.add_argument(
        "--iterations",
        type=positive,
        default=30,
        help="whatif, infer: timed calls per measurement (default 30)",
    )
    parser.add_argument(
        "--dataset",
        choices=["highd", "ngsim"],
        default=None,
        help="fit: highd (default); profile: ngsim (default)",
    )
    parser.add_argument("--repeats", type=int, default=5, help="startup: runs of each command (default 5)")
    parser.add_argument(
        "--sweep",
        type=Path,
        default=None,
        help="startup: a sweep directory for epn-report (default: build a two-job sweep of rules)",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="infer, whatif, profile: model.compile=true (the decoders' recurrence compiled at inference; "
        "training steps are eager either way)",
    )
    parser.add_argument("--device", default=None, help="cpu or cuda (default: cuda if available)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.what in ("fit", "all"):
        from epn_lightning.benchmarks.fit import WARMUP_BATCHES

        if args.batches <= WARMUP_BATCHES:
            parser.error(f"--batches must exceed the {WARMUP_BATCHES} warm-up batches, found {args.batches}")
    setup_console("epn-bench")
    net = dict(args.net) or None  # model.net settings on the variant's defaults
    net_overrides = tuple(f"model.net.{key}={json.dumps(value)}" for key, value in (net or {}).items())  # fit
    precisions = PRECISIONS if args.precision == "both" else (args.precision,)
    figures: dict[str, object] = {}
    if args.what in ("prepare", "all"):
        from epn_lightning.benchmarks.prepare_speed import run_prepare_benchmark

        figures["prepare"] = run_prepare_benchmark(args.raw_root, simulate=args.what == "prepare")
    if args.what in ("train", "infer", "all"):
        from epn_lightning.benchmarks.model import bundled_batch

        real = bundled_batch("ngsim")
    if args.what in ("train", "all"):
        from epn_lightning.benchmarks.model import run_train_benchmark

        figures["train"] = run_train_benchmark(
            args.variant, device=args.device, precisions=precisions, real_batch=real, net=net
        )
    if args.what in ("infer", "all"):
        from epn_lightning.benchmarks.model import run_infer_benchmark

        figures["infer"] = run_infer_benchmark(
            args.variant,
            device=args.device,
            precisions=precisions,
            real_batch=real,
            iterations=args.iterations,
            compile=args.compile,
            net=net,
        )
    if args.what in ("fit", "all"):
        from epn_lightning.benchmarks.fit import format_phase_table, run_fit_benchmark

        trainer_precision = {"32": "32-true", "bf16": "bf16-mixed"}
        accelerator = (
            ()
            if args.device is None
            else (f"trainer.accelerator={'gpu' if args.device == 'cuda' else 'cpu'}",)
        )
        figures["fit"] = {
            p: run_fit_benchmark(
                args.dataset or "highd",
                args.variant,
                args.batches,
                precision=trainer_precision[p],
                overrides=accelerator + net_overrides,
                profile=args.profile,
            )
            for p in precisions
        }
        for p, fit in figures["fit"].items():
            if "profile" in fit:
                title = f"== fit phases per batch ({args.variant}, {p}) =="
                print(f"{title}\n{format_phase_table(fit['profile'])}")
    if args.what in ("whatif", "all"):
        from epn_lightning.benchmarks.whatif import run_whatif_benchmark

        figures["whatif"] = run_whatif_benchmark(
            args.variant, device=args.device, iterations=args.iterations, compile=args.compile, net=net
        )
    if args.what == "startup":
        from epn_lightning.benchmarks.startup import run_startup_benchmark

        figures["startup"] = run_startup_benchmark(args.repeats, args.sweep)
    if args.what == "profile":
        from epn_lightning.benchmarks.profile import run_profile

        precision = "32" if args.precision == "both" else args.precision
        dataset = args.dataset or "ngsim"
        tables = run_profile(
            args.variant, dataset, precision=precision, device=args.device, compile=args.compile, net=net
        )
        for name, table in tables.items():
            print(f"== {name} ({args.variant}, {precision}) ==\n{table}")
        figures["profile"] = tables
        if args.json is not None:
            args.json.write_text(json.dumps(figures, indent=2))
        return
    text = json.dumps(figures, indent=2, default=str)
    print(text)
    if args.json is not None:
        args.json.write_text(text)


if __name__ == "__main__":
    main()
