"""Paper-format tables (EPN Tables 1-4) as Markdown and CSV, from metrics.json payloads; the
tables over a sweep's seeds are in report/seed_tables.py."""

import math
from collections.abc import Sequence
from typing import Any

from epn_lightning import units
from epn_lightning.metrics.names import QUANTITIES
from epn_lightning.report.cells import DASH, _bold, _cell_text, _csv, _md, fmt, signed
from epn_lightning.report.seed_tables import mean_interval, paired_table, seed_table
from epn_lightning.report.sweep_rows import (
    SweepRow,
    _datasets,
    _horizons,
    _ok,
    _sweep_horizons,
    sort_rows,
    variant_label,
)

__all__ = [
    "SweepRow",
    "ade_fde_table",
    "mean_interval",
    "paired_table",
    "rmse_table",
    "seed_table",
    "signed",
    "table1",
    "table4",
    "variant_label",
]
"""This module's tables, and the names tests and analysis/ import from here (their homes:
report/cells.py, report/seed_tables.py, report/sweep_rows.py)."""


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


def _best(rows: Sequence[SweepRow], quantity: str, horizon: str) -> float | None:
    """Lowest value as displayed (rounded to 2 decimals), so equal-looking cells are all bold."""
    shown = [float(fmt(row.metrics[quantity][horizon])) for row in _ok(rows)]
    shown = [v for v in shown if not math.isnan(v)]
    return min(shown) if shown else None


def _is_best(value: float, best: float | None) -> bool:
    return best is not None and float(fmt(value)) == best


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
