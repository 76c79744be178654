"""Paper-format tables (EPN Tables 1-4) as Markdown and CSV, from metrics.json payloads."""

import csv
import io
import math
import re
import statistics
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

from epn_lightning import units
from epn_lightning.metrics.names import QUANTITIES, horizon_key
from epn_lightning.models.variants import VARIANTS as MODEL_VARIANTS

VARIANTS: Final[tuple[tuple[str, str], ...]] = tuple(
    (key, spec.label) for key, spec in MODEL_VARIANTS.items()
)
"""Table 4 rows in paper order (ablation variants, then baselines): config key -> label."""

_ALIASES: Final[dict[str, str]] = {
    "cv": "constant_velocity",
    "constvel": "constant_velocity",
    "epnnp": "epn_no_plan",
    "epnwithoutplan": "epn_no_plan",
    "epnnoego": "epn_no_plan",
}

DASH: Final[str] = "—"


def _squash(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


_BY_SQUASHED: Final[dict[str, str]] = {
    **{_squash(key): key for key, _ in VARIANTS},
    **{_squash(label): key for key, label in VARIANTS},
    **_ALIASES,
}


def canonical_variant(variant: str) -> str | None:
    """The VARIANTS key of a variant spelled as key or label ("EPN (R)", "epn-r" -> "epn_r")."""
    return _BY_SQUASHED.get(_squash(variant))


def variant_label(variant: str) -> str:
    """Paper label of a variant; unknown variants keep their own name."""
    key = canonical_variant(variant)
    return dict(VARIANTS)[key] if key else variant


def setting_label(variant: str, setting: str = "") -> str:
    """Paper label of a variant, followed by the sweep's other overrides of that job, if any."""
    label = variant_label(variant)
    return f"{label} ({setting})" if setting else label


def variant_rank(variant: str) -> int:
    """Position in paper order; unknown variants sort after every known one."""
    key = canonical_variant(variant)
    keys = [k for k, _ in VARIANTS]
    return keys.index(key) if key else len(keys)


@dataclass
class SweepRow:
    """One job of a sweep: its metrics.json payload when it succeeded, the reason when it failed."""

    variant: str
    label: str
    status: Literal["ok", "failed", "running"]
    metrics: dict[str, Any] | None
    error: str | None
    job_dir: Path
    seed: int | None = None  # the job's `seed` when its config names one
    setting: str = ""  # the job's overrides that vary across the sweep, other than model and seed


def fmt(value: float) -> str:
    """Two decimals, as in the paper."""
    return f"{value:.2f}"


def _cell_text(text: str) -> str:
    """Make free text safe inside a Markdown table cell."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on else text


def _md(header: Sequence[str], body: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def _csv(header: Sequence[str], body: Iterable[Sequence[Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(body)
    return buffer.getvalue()


def _horizons(metrics: dict[str, Any]) -> list[str]:
    return list(metrics["rmse"].keys())


def _caption(metrics: dict[str, Any], what: str) -> str:
    return (
        f"Table: {what} (m) of {metrics.get('model', '?')} on {metrics.get('dataset', '?')}; "
        f"protocol: {metrics['protocol']}; N = {metrics['samples']} samples; "
        f"miss rate (FDE at the last horizon > {units.MISS_THRESHOLD_M:g} m) = {fmt(metrics['miss_rate'])}."
    )


def rmse_table(metrics: dict[str, Any]) -> tuple[str, str]:
    """Tables 1-2 format for one model: rows 1s..5s, column RMSE. Returns (markdown, csv)."""
    horizons = _horizons(metrics)
    md = _md(["Prediction duration", "RMSE"], ([h, fmt(metrics["rmse"][h])] for h in horizons))
    csv_text = _csv(["horizon", "rmse"], ([h, metrics["rmse"][h]] for h in horizons))
    return _caption(metrics, "RMSE") + "\n\n" + md, csv_text


def ade_fde_table(metrics: dict[str, Any]) -> tuple[str, str]:
    """Table 3 format for one model: rows 1s..5s, cell "ADE/FDE". Returns (markdown, csv)."""
    horizons = _horizons(metrics)
    cells = ([h, f"{fmt(metrics['ade'][h])}/{fmt(metrics['fde'][h])}"] for h in horizons)
    md = _md(["Prediction duration", "ADE/FDE"], cells)
    csv_text = _csv(["horizon", "ade", "fde"], ([h, metrics["ade"][h], metrics["fde"][h]] for h in horizons))
    return _caption(metrics, "ADE/FDE") + "\n\n" + md, csv_text


def sort_rows(rows: Sequence[SweepRow]) -> list[SweepRow]:
    """Paper order; rows of the same or unknown variant keep their given order."""
    return sorted(rows, key=lambda row: variant_rank(row.variant))


def _ok(rows: Sequence[SweepRow]) -> list[SweepRow]:
    return [row for row in rows if row.status == "ok" and row.metrics is not None]


def _sweep_horizons(rows: Sequence[SweepRow]) -> list[str]:
    ok = _ok(rows)
    return _horizons(ok[0].metrics) if ok else [horizon_key(h) for h in units.HORIZONS_S]


def _best(rows: Sequence[SweepRow], quantity: str, horizon: str) -> float | None:
    """Lowest value as displayed (rounded to 2 decimals), so equal-looking cells are all bold."""
    shown = [float(fmt(row.metrics[quantity][horizon])) for row in _ok(rows)]
    shown = [v for v in shown if not math.isnan(v)]
    return min(shown) if shown else None


def _is_best(value: float, best: float | None) -> bool:
    return best is not None and float(fmt(value)) == best


def _datasets(rows: Sequence[SweepRow]) -> str:
    names = sorted({str(row.metrics.get("dataset", "?")) for row in _ok(rows)})
    return ", ".join(names) if names else "?"


def _error_text(row: SweepRow) -> str:
    return _cell_text(row.error or "unknown error")


def _status_text(row: SweepRow) -> str:
    """What stands in a row's cells when it has no metrics: "RUNNING: ..." or "FAILED: ..."."""
    return f"{row.status.upper()}: {_error_text(row)}"


def table4(rows: Sequence[SweepRow]) -> tuple[str, str]:
    """Table 4: one row per variant, cells "RMSE/ADE/FDE" per horizon, best per quantity in bold.

    Failed jobs stay in the table as "FAILED: <reason>", unfinished ones as "RUNNING: <since>".
    Returns (markdown, csv).
    """
    rows = sort_rows(rows)
    horizons = _sweep_horizons(rows)
    best = {(q, h): _best(rows, q, h) for q in QUANTITIES for h in horizons}
    body: list[list[str]] = []
    for row in rows:
        if row.status != "ok" or row.metrics is None:
            body.append([_cell_text(row.label), _status_text(row), *[DASH] * (len(horizons) - 1), DASH])
            continue
        m = row.metrics
        cells = [
            "/".join(_bold(fmt(m[q][h]), _is_best(m[q][h], best[(q, h)])) for q in QUANTITIES)
            for h in horizons
        ]
        body.append([_cell_text(row.label), *cells, _cell_text(m["protocol"])])
    caption = (
        f"Table 4: RMSE/ADE/FDE (m) of the ablation variants and baselines on {_datasets(rows)}. "
        "Lowest value per horizon and quantity in bold. Best-of-k (an oracle) and most-likely "
        "numbers are not comparable: see the protocol column."
    )
    md = caption + "\n\n" + _md(["Method", *horizons, "protocol"], body)
    header = [
        "variant",
        "label",
        "status",
        "protocol",
        *[f"{q}_{h}" for q in QUANTITIES for h in horizons],
        "miss_rate",
        "samples",
        "error",
    ]
    csv_body = []
    for row in rows:
        m = row.metrics if row.status == "ok" and row.metrics is not None else None
        values = (
            [m[q][h] for q in QUANTITIES for h in horizons] if m else [""] * (len(QUANTITIES) * len(horizons))
        )
        csv_body.append(
            [
                row.variant,
                row.label,
                row.status,
                m["protocol"] if m else "",
                *values,
                m["miss_rate"] if m else "",
                m["samples"] if m else "",
                "" if m else (row.error or "unknown error"),
            ]
        )
    return md, _csv(header, csv_body)


def table1(rows: Sequence[SweepRow]) -> str:
    """Table 1 layout: RMSE per horizon (rows), models as columns, best per horizon in bold."""
    rows = sort_rows(rows)
    horizons = _sweep_horizons(rows)
    best = {h: _best(rows, "rmse", h) for h in horizons}
    body = []
    for h in horizons:
        cells = [
            _bold(fmt(row.metrics["rmse"][h]), _is_best(row.metrics["rmse"][h], best[h]))
            if row.status == "ok" and row.metrics is not None
            else row.status.upper()
            for row in rows
        ]
        body.append([h, *cells])
    body.append(["protocol", *[_cell_text(r.metrics["protocol"]) if r.metrics else DASH for r in rows]])
    caption = f"Table 1: RMSE (m) per prediction duration on {_datasets(rows)}; lowest per row in bold."
    failures = [f"- {_cell_text(r.label)}: {_status_text(r)}" for r in rows if r.status != "ok"]
    notes = ("\n" + "\n".join(failures) + "\n") if failures else ""
    return caption + "\n\n" + _md(["Prediction duration", *[_cell_text(r.label) for r in rows]], body) + notes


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


def signed(value: float) -> str:
    """Two decimals with a sign; a value that rounds to zero is "+0.00", never "-0.00"."""
    return f"{round(value, 2) or 0.0:+.2f}"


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
