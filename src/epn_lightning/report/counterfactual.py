"""counterfactual.md / counterfactual.csv: the `counterfactual` block of metrics.json as a table,
one row per intervention and relation (all pairs first)."""

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Final

from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.metrics.names import SHIFT_KEYS
from epn_lightning.metrics.shift_interval import LEVEL, RESAMPLES
from epn_lightning.report.cells import DASH, _csv, _md, fmt

if TYPE_CHECKING:
    from epn_lightning.metrics.counterfactual import ShiftPoints

SHIFT_HEADERS: Final[tuple[str, ...]] = ("true shift", "predicted shift", "shift RMSE", "no-reaction RMSE")
"""Headers of SHIFT_KEYS, in that order."""


def _rows(block: Mapping[str, Any]) -> list[tuple[str, str, Mapping[str, Any]]]:
    rows = []
    for intervention, values in block["interventions"].items():
        rows.append((intervention, "all", values))
        rows += [(intervention, name, values["by_relation"][name]) for name in RELATION_NAMES]
    return rows


def _text(value: float | None) -> str:
    return DASH if value is None else fmt(value)


def _ratio_cells(group: Mapping[str, Any]) -> tuple[str, list[float | str]]:
    """The shift ratio and its scene-bootstrap interval: "0.159 [0.085, 0.230]" and its csv values;
    a dash (empty cells) where the group has none (a block written before they existed)."""
    ratio, interval = group.get("shift_ratio"), group.get("shift_ratio_ci95")
    low, high = (interval["low"], interval["high"]) if interval is not None else ("", "")
    cell = DASH if ratio is None else f"{ratio:.3f}"
    if ratio is not None and interval is not None:
        cell += f" [{low:.3f}, {high:.3f}]"
    return cell, ["" if ratio is None else ratio, low, high]


def counterfactual_table(payload: Mapping[str, Any]) -> tuple[str, str]:
    """(markdown, csv) of payload["counterfactual"]: samples, the longitudinal shifts at the last
    horizon (counterfactual minus factual, m), the shift RMSE over the no-reaction RMSE with its
    interval over resampled scenes (metrics/shift_interval.py), the protocol RMSE there in both
    worlds and, for lane-change interventions, the lateral shifts."""
    block = payload["counterfactual"]
    horizon = block["horizon"]
    lateral_keys = [f"lateral_{key}" for key in SHIFT_KEYS]
    header = [
        "intervention",
        "relation",
        "samples",
        *(f"{text} {horizon} (m)" for text in SHIFT_HEADERS),
        f"shift RMSE / no-reaction RMSE [{LEVEL:.0%} interval, scenes]",
        f"RMSE@{horizon} counterfactual world",
        f"RMSE@{horizon} factual world",
        *(f"lateral {text} {horizon} (m)" for text in SHIFT_HEADERS),
    ]
    body_md, body_csv = [], []
    for intervention, relation, group in _rows(block):
        shifts = [group[key] for key in SHIFT_KEYS]
        values = [
            group["rmse_counterfactual"][horizon],
            group["rmse_factual"][horizon],
            *(group.get(key) for key in lateral_keys),
        ]
        ratio_md, ratio_csv = _ratio_cells(group)
        body_md.append(
            [
                intervention,
                relation,
                str(group["samples"]),
                *map(_text, shifts),
                ratio_md,
                *map(_text, values),
            ]
        )
        body_csv.append(
            [
                intervention,
                relation,
                group["samples"],
                *("" if v is None else v for v in shifts),
                *ratio_csv,
                *("" if v is None else v for v in values),
            ]
        )
    csv_keys = [
        "intervention",
        "relation",
        "samples",
        *SHIFT_KEYS,
        "shift_ratio",
        "shift_ratio_ci95_low",
        "shift_ratio_ci95_high",
        "rmse_counterfactual_m",
        "rmse_factual_m",
        *lateral_keys,
    ]
    caption = (
        f"Table: counterfactual evaluation of {payload.get('model', '?')} on {block['root']}; protocol: "
        f"{payload.get('protocol', '?')}. Shifts are counterfactual minus factual position of the "
        f"target at {horizon}, mean over pairs (longitudinal unless marked lateral; the prediction's "
        "is the mean over its trajectories, under the same latent samples in both worlds); no-reaction "
        f"RMSE is the error of predicting no shift; the interval of their ratio is the central {LEVEL:.0%} "
        f"of {RESAMPLES} resamples of the manifest scenes; RMSE is the protocol's, in each world on the "
        "same pairs."
    )
    return caption + "\n\n" + _md(header, body_md), _csv(csv_keys, body_csv)


def ratio_table(payload: Mapping[str, Any]) -> str:
    """The shift ratios of payload["counterfactual"] (markdown): one row per intervention, one
    column per relation to the ego, each "ratio [low, high]" (a dash where a relation has no
    pairs or nothing reacted): what a test pass on a counterfactual root logs."""
    block = payload["counterfactual"]
    body = [
        [intervention, *(_ratio_cells(values["by_relation"][name])[0] for name in RELATION_NAMES)]
        for intervention, values in block["interventions"].items()
    ]
    caption = (
        f"Table: counterfactual shifts of {payload.get('model', '?')} on {block['root']}: longitudinal shift "
        f"RMSE at {block['horizon']} / no-reaction RMSE, with its {LEVEL:.0%} interval over resampled scenes "
        "in brackets; every column in counterfactual.md."
    )
    return caption + "\n" + _md(["intervention", *RELATION_NAMES], body)


PAIR_COLUMNS: Final[tuple[str, ...]] = (
    "intervention",
    "scene",
    "target_id",
    "relation",
    "true_shift_m",
    "pred_shift_m",
)
"""Columns of counterfactual_pairs.csv: one row per pair, its manifest scene and target id, and
the longitudinal shifts at the block's horizon (m) that counterfactual.csv averages."""


def pairs_csv(points: "ShiftPoints") -> str:
    """counterfactual_pairs.csv of the evaluation's per-pair shifts, in pair order, to four decimals."""
    columns = (
        points.intervention,
        points.scene,
        points.target_id,
        points.relation,
        points.true_m,
        points.pred_m,
    )
    body = [
        (kind, int(scene), int(target), RELATION_NAMES[int(relation)], f"{true:.4f}", f"{pred:.4f}")
        for kind, scene, target, relation, true, pred in zip(*columns, strict=True)
    ]
    return _csv(PAIR_COLUMNS, body)
