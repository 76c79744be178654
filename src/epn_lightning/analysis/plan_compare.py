"""Paired seed-by-seed differences of plan_sensitivity results (later - earlier, 95 % t-intervals).

    python -m epn_lightning.analysis.plan_compare --name plan_test \
        --earlier RUN_A42 RUN_A1 RUN_A2 --later RUN_B42 RUN_B1 RUN_B2

reads <run>/<name>.json of each run (written by `plan_sensitivity --out <run>/<name>`), pairs the
two lists in order (same seed, same position) and prints, per group and quantity, both means,
the mean difference with its Student-t interval (report/tables.py `mean_interval`), the mean
relative difference in % and in how many pairs the later is lower.
"""

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from epn_lightning.report.tables import mean_interval, signed

QUANTITIES: tuple[str, ...] = ("model_rmse", "model_lat", "model_lon", "brake_shift")


def paired_rows(earlier: Sequence[dict], later: Sequence[dict], groups: Sequence[str]) -> list[list[str]]:
    """Table rows (group, quantity, earlier mean, later mean, diff [CI], relative %, later lower in)."""
    if len(earlier) != len(later) or len(earlier) < 2:
        raise ValueError(f"need two equally long lists of >= 2 results, got {len(earlier)} and {len(later)}")
    rows = []
    for group in groups:
        for q in QUANTITIES:
            a = [r["groups"][group][q] for r in earlier]
            b = [r["groups"][group][q] for r in later]
            diff = [y - x for x, y in zip(a, b, strict=True)]
            mean, low, high = mean_interval(diff)
            # relative change only for errors: a shift of about 0 m makes a ratio meaningless
            rel = (
                "–"
                if q == "brake_shift"
                else f"{sum(d / x for d, x in zip(diff, a, strict=True)) / len(diff) * 100.0:+.1f} %"
            )
            lower = sum(d < 0 for d in diff)
            rows.append(
                [
                    group,
                    q,
                    f"{sum(a) / len(a):.2f}",
                    f"{sum(b) / len(b):.2f}",
                    f"{signed(mean)} [{signed(low)}, {signed(high)}]",
                    rel,
                    f"{lower} of {len(diff)}",
                ]
            )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--earlier", nargs="+", type=Path, required=True)
    parser.add_argument("--later", nargs="+", type=Path, required=True)
    parser.add_argument("--name", default="plan_test", help="result file name under each run (no suffix)")
    parser.add_argument("--groups", nargs="+", default=["all", "lane_change", "follower", "leader", "side"])
    args = parser.parse_args(argv)
    load = lambda runs: [json.loads((run / f"{args.name}.json").read_text()) for run in runs]  # noqa: E731
    rows = paired_rows(load(args.earlier), load(args.later), args.groups)
    header = [
        "group",
        "quantity",
        "earlier",
        "later",
        "later - earlier [95 % CI]",
        "relative",
        "later lower in",
    ]
    print("| " + " | ".join(header) + " |\n" + "| --- " * len(header) + "|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
