"""The counterfactual evaluation of a model on a counterfactual root (data/counterfactual.py).

For each intervention, the model predicts every pair (data/pairing.py) twice, in the factual
and in the intervened world, with the same latent draws (the global RNG seeded the same before
both forwards; the CVAE's z depends only on the batch size, not on the plan). Nothing but the
model's forward is called; the global RNG is left as it was.
"""

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import Any, Final

import lightning.pytorch as pl
import numpy as np
import torch

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.counterfactual import LONGITUDINAL, Manifest, is_counterfactual_root, read_manifest
from epn_lightning.data.pairing import Pairs, check_recordings, check_same_history, intervention_pairs
from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.metrics.breakdown import DisplacementBreakdown
from epn_lightning.metrics.counterfactual import CounterfactualMetrics, ShiftPoints, WorldPrediction
from epn_lightning.metrics.selection import Protocol, Rule
from epn_lightning.metrics.shift_interval import shift_ratio, shift_ratio_interval

SEED: Final[int] = 20_240_601
"""Base of the per-batch seed of the paired forwards (batch i: SEED + i)."""


def counterfactual_manifest(datamodule: Any) -> Manifest | None:
    """The checked manifest when the datamodule's `data_root` is a counterfactual root, else None
    (DataFormatError for a bad manifest, before any work)."""
    root = getattr(datamodule, "data_root", None)
    if root is None or not is_counterfactual_root(root):
        return None
    return read_manifest(root)


def model_protocol(model: pl.LightningModule) -> tuple[Protocol, Rule, dict[str, int]]:
    """The protocol, best-of-k rule and horizon steps of the model's own test metrics."""
    metrics = model.test_metrics
    (breakdown,) = [m for m in metrics.values() if isinstance(m, DisplacementBreakdown)]
    return metrics.protocol, metrics.rule, dict(zip(breakdown.horizons, breakdown.steps, strict=True))


def paired_forward(
    model: pl.LightningModule, factual: TrajectoryBatch, counterfactual: TrajectoryBatch, seed: int
) -> tuple[WorldPrediction, WorldPrediction]:
    """Both worlds' predictions of a batch of pairs, the global RNG seeded with `seed` before each."""
    out = []
    for batch in (factual, counterfactual):
        torch.manual_seed(seed)
        pred, probs = model(batch)  # (B, K, T, 2), (B, K) | None
        out.append(
            WorldPrediction(
                pred=pred.float().cpu(),
                probs=None if probs is None else probs.float().cpu(),
                fut=batch.fut.cpu(),
                lat_label=batch.lat_label.cpu(),
                lon_label=batch.lon_label.cpu(),
            )
        )
    return out[0], out[1]


@dataclass
class CounterfactualResult:
    block: dict[str, Any]  # metrics.json `counterfactual`
    points: ShiftPoints  # per pair, for counterfactual_shift.png and counterfactual_pairs.csv


def _evaluate_pairs(
    model: pl.LightningModule, pairs: Pairs, metrics: CounterfactualMetrics, batch_size: int, smoothed: bool
) -> tuple[list[np.ndarray], ...]:
    """Update `metrics` with every pair; returns the pairs' (relation, true, predicted
    longitudinal shift, scene, target id), each a list of one array per batch (`shift_columns`
    joins them)."""
    device = model.device
    relation, true, predicted, scene, target = [], [], [], [], []
    for number, start in enumerate(range(0, len(pairs), batch_size)):
        index = list(range(start, min(start + batch_size, len(pairs))))
        factual = pairs.factual.__getitems__(index)
        counterfactual = pairs.counterfactual.__getitems__(index)
        check_same_history(factual, counterfactual, pairs.keys.iloc[index], pairs.world, smoothed)
        seen, seen_cf = paired_forward(model, factual.to(device), counterfactual.to(device), SEED + number)
        metrics.update(seen, seen_cf, factual.relation)
        shift, shift_pred = metrics.shifts(seen, seen_cf)  # (B, 2) each
        relation.append(factual.relation.numpy())
        true.append(shift[:, 1].numpy())
        predicted.append(shift_pred[:, 1].numpy())
        keys = pairs.keys.iloc[index]
        scene.append(keys["scene"].to_numpy())
        target.append(keys["target_id"].to_numpy())
    return relation, true, predicted, scene, target


def add_shift_ratios(
    block: dict[str, Any], relation: np.ndarray, true: np.ndarray, predicted: np.ndarray, scene: np.ndarray
) -> None:
    """Add `shift_ratio` and `shift_ratio_ci95` (metrics/shift_interval.py; longitudinal) to an
    intervention's block (all pairs) and to each of its `by_relation` groups, from that
    intervention's pairs (N,) (relation index, true and predicted shift, manifest scene); null
    where a group has no pairs or no reaction."""
    groups = {None: block, **{i: block["by_relation"][name] for i, name in enumerate(RELATION_NAMES)}}
    for index, group in groups.items():
        rows = slice(None) if index is None else relation == index
        ratio = shift_ratio(true[rows], predicted[rows])
        interval = None if ratio is None else shift_ratio_interval(true[rows], predicted[rows], scene[rows])
        group["shift_ratio"] = ratio
        group["shift_ratio_ci95"] = (
            None if interval is None else dict(zip(("low", "high"), interval, strict=True))
        )


def shift_columns(chunks: list[tuple[list[np.ndarray], ...]]) -> list[np.ndarray]:
    """(relation (N,) int64, true shift (N,) float32, predicted shift (N,) float32, scene (N,)
    int64, target id (N,) int64), the chunks' lists joined in order; empty columns when there
    are none."""
    columns: list[list[np.ndarray]] = [[], [], [], [], []]
    for chunk in chunks:
        for column, arrays in zip(columns, chunk, strict=True):
            column.extend(arrays)
    dtypes = (np.int64, np.float32, np.float32, np.int64, np.int64)
    return [
        np.concatenate(column).astype(dtype, copy=False) if column else np.zeros(0, dtype)
        for column, dtype in zip(columns, dtypes, strict=True)
    ]


@torch.no_grad()
def evaluate_counterfactual(
    model: pl.LightningModule,
    datamodule: Any,
    manifest: Manifest,
    forward_context: Callable[[], AbstractContextManager[Any]] = nullcontext,
) -> CounterfactualResult:
    """The `counterfactual` block (docs/design.md) of `model` on the test split of `datamodule`
    (whose data_root is manifest.root) and the figure's points. `forward_context` wraps the
    forwards (the trainer's precision, as in its test pass)."""
    if not datamodule.datasets:
        datamodule.setup("test")
    check_recordings(manifest, datamodule.recording_names)
    protocol, rule, steps = model_protocol(model)
    smoothed = datamodule.preprocess.kinematics == "smoothed"
    devices = [model.device.index or 0] if model.device.type == "cuda" else []
    interventions: dict[str, Any] = {}
    kinds: list[str] = []
    parts: list[tuple[list[np.ndarray], ...]] = []
    training = model.training
    model.eval()
    try:
        with torch.random.fork_rng(devices=devices), forward_context():
            for intervention in manifest.interventions:
                pairs = intervention_pairs(datamodule, manifest, intervention)
                metrics = CounterfactualMetrics(protocol, rule, steps)
                parts.append(_evaluate_pairs(model, pairs, metrics, datamodule.batch_size, smoothed))
                kinds += [intervention] * len(pairs)
                interventions[intervention] = {
                    "scenes": len(manifest.scenes(intervention)),
                    "unpaired": pairs.unpaired,
                    **metrics.compute(lateral=intervention not in LONGITUDINAL),
                }
    finally:
        model.train(training)
    block = {"root": str(manifest.root), "horizon": list(steps)[-1], "interventions": interventions}
    relation, true, predicted, scene, target = shift_columns(parts)
    kind = np.asarray(kinds, dtype=object)  # (N,)
    for intervention, values in interventions.items():
        rows = kind == intervention
        add_shift_ratios(values, relation[rows], true[rows], predicted[rows], scene[rows])
    return CounterfactualResult(block, ShiftPoints(kinds, relation, true, predicted, scene, target))
