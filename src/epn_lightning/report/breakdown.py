"""The `breakdown` block of metrics.json and its tables (one run: breakdown.md/.csv; a sweep: mean ± std).

Block layout (horizon keys "1s".."5s"; a group without samples has null values):
  by_axis: {samples, lateral: {rmse, ade, fde}, longitudinal: {rmse, ade, fde}}
  by_maneuver: {keep, left, right, normal, brake, lane_change}: group
  by_relation: {follower, leader, side, other}: group
  lateral_oracle: {label, samples, rmse, ade, fde}
  group = {samples, rmse, ade, fde (2-D), lateral, longitudinal, lateral_oracle: {rmse, ade, fde}}
"""

import csv
import io
import math
import statistics
from collections.abc import Mapping, Sequence
from typing import Any

from epn_lightning.metrics.names import AXES, GROUPS, LATERAL_ORACLE_LABEL, QUANTITIES

PREFIX = "breakdown/"


def _number(value: Any) -> float | None:
    number = float(value)
    return None if math.isnan(number) else number


def _quantities(flat: Mapping[str, Any], group: str, axis: str, horizons: Sequence[str]) -> dict[str, Any]:
    return {q: {h: _number(flat[f"{group}/{axis}/{q}_{h}"]) for h in horizons} for q in QUANTITIES}


def _group(flat: Mapping[str, Any], group: str, horizons: Sequence[str]) -> dict[str, Any]:
    block: dict[str, Any] = {"samples": int(flat[f"{group}/samples"])}
    block.update(_quantities(flat, group, "2d", horizons))
    for axis in AXES[1:]:
        block[axis] = _quantities(flat, group, axis, horizons)
    return block


def breakdown_block(flat: Mapping[str, Any], horizons: Sequence[str]) -> dict[str, Any] | None:
    """The `breakdown` block from flat metric names without stage prefix (`breakdown/all/...`);
    None when the values hold no breakdown."""
    values = {key[len(PREFIX) :]: value for key, value in flat.items() if key.startswith(PREFIX)}
    if not values:
        return None
    every = _group(values, "all", horizons)
    block: dict[str, Any] = {
        "by_axis": {
            "samples": every["samples"],
            "lateral": every["lateral"],
            "longitudinal": every["longitudinal"],
        }
    }
    for name in ("by_maneuver", "by_relation"):
        groups = [g.split("/", 1)[1] for g in GROUPS if g.startswith(f"{name}/")]
        block[name] = {g: _group(values, f"{name}/{g}", horizons) for g in groups}
    block["lateral_oracle"] = {
        "label": LATERAL_ORACLE_LABEL,
        "samples": every["samples"],
        **every["lateral_oracle"],
    }
    return block


def group_rows(payload: Mapping[str, Any]) -> list[tuple[str, str, Mapping[str, Any]]]:
    """(block name, group, group values) of a metrics.json payload: "all" (its 2-D values,
    by_axis and the oracle), then every group of the breakdown."""
    block = payload["breakdown"]
    every = {
        **{q: payload[q] for q in QUANTITIES},
        "samples": block["by_axis"]["samples"],
        "lateral": block["by_axis"]["lateral"],
        "longitudinal": block["by_axis"]["longitudinal"],
        "lateral_oracle": {q: block["lateral_oracle"][q] for q in QUANTITIES},
    }
    rows: list[tuple[str, str, Mapping[str, Any]]] = [("all", "all", every)]
    for name in ("by_maneuver", "by_relation"):
        rows += [(name, group, values) for group, values in block[name].items()]
    return rows


def _value(group: Mapping[str, Any], axis: str, quantity: str, horizon: str) -> float | None:
    table = group.get(quantity) if axis == "2d" else group.get(axis, {}).get(quantity)
    return None if table is None else table.get(horizon)


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}"


def _csv(rows: Sequence[Sequence[Any]]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(rows)
    return buffer.getvalue()


def _md(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in body]) + "\n"


SUMMARY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("2d", "rmse", "RMSE"),
    ("lateral", "rmse", "lateral RMSE"),
    ("longitudinal", "rmse", "longitudinal RMSE"),
    ("lateral_oracle", "rmse", "lateral RMSE, lateral best-of-k (oracle)"),
    ("lateral", "fde", "lateral FDE"),
    ("longitudinal", "fde", "longitudinal FDE"),
)
"""(axis, quantity, header) of the per-group table, at the last horizon."""


def breakdown_table(payload: Mapping[str, Any]) -> tuple[str, str]:
    """breakdown.md (per-axis errors per horizon; per-group errors at the last horizon) and
    breakdown.csv (every value: block, group, axis, quantity, horizon, value, samples)."""
    block = payload["breakdown"]
    rows = group_rows(payload)
    horizons = list(block["by_axis"]["lateral"]["rmse"])
    last = horizons[-1]
    axis_header = ["Prediction duration"] + [
        f"{axis.replace('_', ' ')} {q.upper()}" for axis in AXES[1:] for q in QUANTITIES
    ]
    every = rows[0][2]
    axis_body = [[h] + [_fmt(_value(every, a, q, h)) for a in AXES[1:] for q in QUANTITIES] for h in horizons]
    group_header = ["Samples", "group", "N"] + [f"{text} {last}" for _, _, text in SUMMARY_COLUMNS]
    group_body = [
        [name.replace("_", " "), group, str(values["samples"])]
        + [_fmt(_value(values, a, q, last)) for a, q, _ in SUMMARY_COLUMNS]
        for name, group, values in rows
    ]
    selection = payload.get("protocol", "?")
    caption = (
        f"Table: error breakdown (m) of {payload.get('model', '?')} on {payload.get('dataset', '?')}: "
        f"the trajectory chosen by {selection}, split into its lateral (x) and longitudinal (y) parts "
        f"and by sample group. Lateral oracle: {LATERAL_ORACLE_LABEL} (not comparable with the rest)."
    )
    md = caption + "\n\n" + _md(axis_header, axis_body) + "\n" + _md(group_header, group_body)
    lines: list[list[Any]] = [["block", "group", "axis", "quantity", "horizon", "value", "samples"]]
    for name, group, values in rows:
        for axis in AXES:
            for q in QUANTITIES:
                for h in horizons:
                    value = _value(values, axis, q, h)
                    lines.append([name, group, axis, q, h, "" if value is None else value, values["samples"]])
    return md, _csv(lines)


def _mean_std_text(values: Sequence[float]) -> str:
    if not values:
        return "—"
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{statistics.fmean(values):.2f} ± {statistics.stdev(values):.2f}"


SWEEP_CELLS: tuple[tuple[str, str, str, str], ...] = (
    ("all", "2d", "rmse", "RMSE"),
    ("all", "lateral", "rmse", "lateral RMSE"),
    ("all", "longitudinal", "rmse", "longitudinal RMSE"),
    ("all", "lateral_oracle", "rmse", "lateral RMSE, oracle"),
    ("lane_change", "lateral", "rmse", "lane changes: lateral RMSE"),
    ("lane_change", "lateral_oracle", "rmse", "lane changes: lateral RMSE, oracle"),
    ("follower", "2d", "rmse", "followers: RMSE"),
    ("follower", "longitudinal", "rmse", "followers: longitudinal RMSE"),
    ("leader", "2d", "rmse", "leaders: RMSE"),
)
"""(group, axis, quantity, header) of the sweep table, at the last horizon."""


def sweep_breakdown_table(
    groups: Sequence[tuple[str, str, Sequence[Mapping[str, Any]]]],
) -> tuple[str, str] | None:
    """Mean ± sample std over runs (seeds) of the breakdown, per method: (label, protocol,
    payloads of its runs). Markdown: the SWEEP_CELLS at the last horizon; CSV: every value's
    mean and std. None when no run has a breakdown."""
    groups = [(label, protocol, [p for p in runs if "breakdown" in p]) for label, protocol, runs in groups]
    groups = [g for g in groups if g[2]]
    if not groups:
        return None
    horizons = list(groups[0][2][0]["breakdown"]["by_axis"]["lateral"]["rmse"])
    last = horizons[-1]
    body: list[list[str]] = []
    lines: list[list[Any]] = [
        ["method", "protocol", "runs", "block", "group", "axis", "quantity", "horizon", "mean", "std"]
    ]
    for label, protocol, runs in groups:
        tables = [{group: values for _, group, values in group_rows(p)} for p in runs]
        cells = []
        for group, axis, q, _ in SWEEP_CELLS:
            found = [_value(t[group], axis, q, last) for t in tables]
            cells.append(_mean_std_text([v for v in found if v is not None]))
        body.append([label.replace("|", "\\|"), str(len(runs)), *cells, protocol])
        for name, group, _ in group_rows(runs[0]):
            for axis in AXES:
                for q in QUANTITIES:
                    for h in horizons:
                        found = [v for t in tables if (v := _value(t[group], axis, q, h)) is not None]
                        if not found:
                            continue
                        std = statistics.stdev(found) if len(found) > 1 else 0.0
                        lines.append(
                            [
                                label,
                                protocol,
                                len(runs),
                                name,
                                group,
                                axis,
                                q,
                                h,
                                statistics.fmean(found),
                                std,
                            ]
                        )
    header = ["Method", "runs", *[f"{text} {last}" for *_, text in SWEEP_CELLS], "protocol"]
    caption = (
        f"Error breakdown (m) at {last}, mean ± sample standard deviation over runs (seeds): the "
        "selected trajectory's lateral (x) and longitudinal (y) parts, lane-change samples, followers "
        f"(the ego directly ahead) and leaders (the ego directly behind). Oracle: {LATERAL_ORACLE_LABEL}."
    )
    return caption + "\n\n" + _md(header, body), _csv(lines)
