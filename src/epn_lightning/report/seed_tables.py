"""Tables over the seeds of a sweep: mean ± std per method (`seed_table`) and per-seed paired
differences between two methods with their Student-t intervals (`paired_table`)."""

import math
import statistics
from collections import Counter
from collections.abc import Sequence

from epn_lightning.report.cells import _bold, _cell_text, _csv, _md, fmt, signed
from epn_lightning.report.sweep_rows import (
    SweepRow,
    _datasets,
    _ok,
    _sweep_horizons,
    setting_label,
    sort_rows,
)


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for one value)."""
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def _mean_std_text(mean: float, std: float, runs: int) -> str:
    """ "2.50 ± 0.71"; a single run shows its value alone."""
    return f"{fmt(mean)} ± {fmt(std)}" if runs > 1 else fmt(mean)


def seed_groups(rows: Sequence[SweepRow]) -> list[list[SweepRow]]:
    """Successful rows grouped by (variant, setting, dataset, protocol), in paper order; within a
    group by seed (rows without one last, in their given order)."""
    groups: dict[tuple[str, str, str, str], list[SweepRow]] = {}
    for row in sort_rows(_ok(rows)):
        key = (row.variant, row.setting, str(row.metrics.get("dataset", "?")), str(row.metrics["protocol"]))
        groups.setdefault(key, []).append(row)
    return [sorted(group, key=_seed_order) for group in groups.values()]


def _seed_order(row: SweepRow) -> tuple[bool, int]:
    return row.seed is None, row.seed if row.seed is not None else 0


def seed_table(rows: Sequence[SweepRow]) -> tuple[str, str] | None:
    """Mean ± sample std over the jobs (seeds) of each variant; None when no variant ran twice.

    Markdown cells: RMSE per horizon, then ADE and FDE at the last horizon, then the RMSE at the
    last horizon of every job (seed order), so a reader sees the spread behind each mean.
    Returns (markdown, csv).
    """
    groups = seed_groups(rows)
    if not any(len(group) > 1 for group in groups):
        return None
    horizons = _sweep_horizons(rows)
    last = horizons[-1]
    columns = [("rmse", h) for h in horizons] + [("ade", last), ("fde", last)]
    stats = [
        {col: _mean_std([r.metrics[col[0]][col[1]] for r in group]) for col in columns} for group in groups
    ]
    best = {col: min(float(fmt(s[col][0])) for s in stats) for col in columns}
    body, csv_body = [], []
    for group, stat in zip(groups, stats, strict=True):
        first = group[0]
        seeds = [r.seed for r in group]
        cells = [
            _bold(_mean_std_text(*stat[c], runs=len(group)), float(fmt(stat[c][0])) == best[c])
            for c in columns
        ]
        per_seed = ", ".join(
            f"{fmt(r.metrics['rmse'][last])}" + (f" (seed {r.seed})" if r.seed is not None else "")
            for r in group
        )
        body.append(
            [
                _cell_text(setting_label(first.variant, first.setting)),
                str(len(group)),
                *cells,
                per_seed,
                _cell_text(first.metrics["protocol"]),
            ]
        )
        csv_body.append(
            [
                first.variant,
                first.setting,
                first.metrics["protocol"],
                len(group),
                " ".join("" if seed is None else str(seed) for seed in seeds),
                *[value for c in columns for value in stat[c]],
            ]
        )
    header = [
        "Method",
        "runs",
        *[f"RMSE {h}" for h in horizons],
        f"ADE {last}",
        f"FDE {last}",
        f"RMSE {last} per run",
        "protocol",
    ]
    caption = (
        f"Mean ± sample standard deviation over runs (seeds) per variant on {_datasets(rows)}, in m. "
        "Lowest mean per column in bold. Best-of-k (an oracle) and most-likely numbers are not comparable."
    )
    csv_header = [
        "variant",
        "setting",
        "protocol",
        "runs",
        "seeds",
        *[f"{q}_{h}_{stat}" for q, h in columns for stat in ("mean", "std")],
    ]
    return caption + "\n\n" + _md(header, body), _csv(csv_header, csv_body)


def _by_seed(group: Sequence[SweepRow]) -> dict[int, SweepRow]:
    """Seed -> run, for the runs of a group whose seed is known and unique within the group."""
    counts = Counter(row.seed for row in group)
    return {row.seed: row for row in group if row.seed is not None and counts[row.seed] == 1}


def mean_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the Student-t confidence interval of the mean of >= 2 values."""
    from scipy import stats as scipy_stats  # slow to import: only where an interval is drawn

    if len(values) < 2:
        raise ValueError(f"a confidence interval needs at least 2 values, got {len(values)}")
    mean, std = _mean_std(values)
    half = float(scipy_stats.t.ppf(0.5 + confidence / 2, len(values) - 1)) * std / math.sqrt(len(values))
    return mean, mean - half, mean + half


def paired_table(rows: Sequence[SweepRow], confidence: float = 0.95) -> tuple[str, str] | None:
    """Per-seed differences between two methods run with the same seeds; None when no two do.

    For every two seed groups (`seed_groups`) with the same dataset and protocol and at least two
    seeds in common: later method (paper order) minus earlier, seed by seed, at the last horizon
    (RMSE, ADE, FDE): the mean and its Student-t interval, the seeds in which the later method's
    RMSE is lower, and whether the interval separates the two. Returns (markdown, csv).
    """
    groups = seed_groups(rows)
    horizons = _sweep_horizons(rows)
    last = horizons[-1]
    columns = [("rmse", last), ("ade", last), ("fde", last)]
    by_seed = {id(group): _by_seed(group) for group in groups}
    body, csv_body = [], []
    for i, earlier in enumerate(groups):
        for later in groups[i + 1 :]:
            same = ("dataset", "protocol")
            if any(earlier[0].metrics.get(key) != later[0].metrics.get(key) for key in same):
                continue
            early_runs, late_runs = by_seed[id(earlier)], by_seed[id(later)]
            seeds = [seed for seed in early_runs if seed in late_runs]
            if len(seeds) < 2:
                continue
            diffs = {
                (q, h): [late_runs[s].metrics[q][h] - early_runs[s].metrics[q][h] for s in seeds]
                for q, h in columns
            }
            intervals = {column: mean_interval(values, confidence) for column, values in diffs.items()}
            mean, low, high = intervals[columns[0]]
            verdict = "later lower" if high < 0 else "later higher" if low > 0 else "not separated"
            wins = sum(diff < 0 for diff in diffs[columns[0]])
            names = [setting_label(g[0].variant, g[0].setting) for g in (later, earlier)]
            body.append(
                [
                    _cell_text(f"{names[0]} − {names[1]}"),
                    str(len(seeds)),
                    *[f"{signed(m)} [{signed(lo)}, {signed(hi)}]" for m, lo, hi in intervals.values()],
                    f"{wins} of {len(seeds)}",
                    verdict,
                ]
            )
            csv_body.append(
                [
                    later[0].variant,
                    later[0].setting,
                    earlier[0].variant,
                    earlier[0].setting,
                    later[0].metrics["protocol"],
                    " ".join(map(str, seeds)),
                    *[value for interval in intervals.values() for value in interval],
                    wins,
                    verdict,
                ]
            )
    if not body:
        return None
    percent = f"{confidence * 100:g} %"
    header = [
        "Later − earlier",
        "seeds",
        *[f"{q.upper()} {last}: mean [{percent} CI]" for q, _ in columns],
        f"later's RMSE {last} lower in",
        "RMSE verdict",
    ]
    caption = (
        f"Paired differences on {_datasets(rows)}, in m: the later method in paper order minus the "
        f"earlier, seed by seed over the seeds both ran, then the mean and its {percent} Student-t "
        "interval. Negative = the later method is better; an interval that contains 0 does not "
        "separate the two. Only methods with the same dataset and protocol are paired."
    )
    csv_header = [
        "later_variant",
        "later_setting",
        "earlier_variant",
        "earlier_setting",
        "protocol",
        "seeds",
        *[f"{q}_{h}_diff_{part}" for q, h in columns for part in ("mean", "low", "high")],
        "later_rmse_lower",
        "rmse_verdict",
    ]
    return caption + "\n\n" + _md(header, body), _csv(csv_header, csv_body)
