"""Counterfactual shifts: how far the true and the predicted endpoint move when the ego's future
is intervened on, per relation to the ego, and the protocol RMSE in both worlds.

A pair is one target at one time t seen in two worlds (data/counterfactual.py): the factual one
and one where the ego's future was replaced. Its history and neighbours are the same in both;
the plan (the ego's future) and the target's true future differ. The model predicts both with
the same latent draws, so a model that ignores the plan predicts no shift at all.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import torch
from torch import Tensor
from torchmetrics import Metric

from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.metrics.breakdown import DisplacementBreakdown, breakdown_groups
from epn_lightning.metrics.displacement import TrajectoryMetrics
from epn_lightning.metrics.names import SHIFT_KEYS, Protocol, Rule

AXIS_PREFIXES: Final[tuple[str, str]] = ("lateral_", "")
"""Key prefix per canonical axis (x lateral, y longitudinal): `lateral_true_shift_m`, `true_shift_m`."""
ALL: Final[str] = "all"
"""The group of every pair, beside the relations."""


def endpoint_shifts(
    pred: Tensor, pred_cf: Tensor, fut: Tensor, fut_cf: Tensor, step: int
) -> tuple[Tensor, Tensor]:
    """(true (B, 2), predicted (B, 2)) shift of the position at future `step`, counterfactual
    minus factual, [x lateral, y longitudinal]; the prediction's is that of the mean over modes.
    pred, pred_cf (B, K, T, 2) | (B, T, 2); fut, fut_cf (B, T, 2)."""
    modes, modes_cf = (p if p.dim() == 4 else p.unsqueeze(1) for p in (pred.detach(), pred_cf.detach()))
    predicted = modes_cf[:, :, step].mean(dim=1) - modes[:, :, step].mean(dim=1)  # (B, 2)
    return fut_cf[:, step] - fut[:, step], predicted


class CounterfactualShift(Metric):
    """Per relation (RELATION_NAMES) and axis: mean true shift, mean predicted shift, RMS of
    their difference and RMS of the true shift (the error of predicting no reaction), in m.
    Sums and counts only (dist_reduce_fx="sum"); a relation without pairs gives NaN."""

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    def __init__(self, step: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.step = step
        shape = (len(RELATION_NAMES), 2)  # (R, axis)
        for name in ("sum_true", "sum_pred", "sum_squared_error", "sum_squared_true"):
            self.add_state(name, default=torch.zeros(shape, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state(
            "count", default=torch.zeros(len(RELATION_NAMES), dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(self, pred: Tensor, pred_cf: Tensor, fut: Tensor, fut_cf: Tensor, relation: Tensor) -> None:
        """pred, pred_cf (B, K, T, 2) in the factual and the counterfactual world; fut, fut_cf
        (B, T, 2) likewise; relation (B,) of the factual sample."""
        true, predicted = (
            s.to(torch.float64) for s in endpoint_shifts(pred, pred_cf, fut, fut_cf, self.step)
        )
        for name, value in (
            ("sum_true", true),
            ("sum_pred", predicted),
            ("sum_squared_error", (predicted - true).square()),
            ("sum_squared_true", true.square()),
        ):
            state = getattr(self, name)
            state += torch.zeros_like(state).index_add_(0, relation, value)  # (R, 2)
        self.count += torch.bincount(relation, minlength=len(RELATION_NAMES))

    def compute(self) -> dict[str, dict[str, Tensor]]:
        """{group: {key: value}} for "all" and every relation; keys SHIFT_KEYS per axis prefix."""
        sums = {
            name: getattr(self, name)
            for name in ("sum_true", "sum_pred", "sum_squared_error", "sum_squared_true")
        }
        groups = {ALL: (slice(None), self.count.sum())}
        groups.update({name: (slice(i, i + 1), self.count[i]) for i, name in enumerate(RELATION_NAMES)})
        out: dict[str, dict[str, Tensor]] = {}
        for group, (rows, count) in groups.items():
            n = count.to(torch.float64)
            total = {name: value[rows].sum(dim=0) for name, value in sums.items()}  # (2,) each
            values = (
                total["sum_true"] / n,
                total["sum_pred"] / n,
                torch.sqrt(total["sum_squared_error"] / n),
                torch.sqrt(total["sum_squared_true"] / n),
            )
            out[group] = {
                f"{prefix}{key}": value[axis]
                for axis, prefix in enumerate(AXIS_PREFIXES)
                for key, value in zip(SHIFT_KEYS, values, strict=True)
            }
            out[group]["samples"] = count.clone()
        return out


@dataclass(frozen=True)
class WorldPrediction:
    """One world's batch of pairs as the metrics read it."""

    pred: Tensor  # (B, K, T, 2) | (B, T, 2)
    probs: Tensor | None  # (B, K) or None
    fut: Tensor  # (B, T, 2)
    lat_label: Tensor  # (B,)
    lon_label: Tensor  # (B,)


class CounterfactualMetrics:
    """The metrics of one intervention: CounterfactualShift at the last horizon and, in each
    world, the protocol RMSE per horizon and relation (the model's own selection through
    TrajectoryMetrics and DisplacementBreakdown, the test pass's formulas)."""

    def __init__(self, protocol: Protocol, rule: Rule, steps: Mapping[str, int]) -> None:
        """`steps`: horizon key ("1s") -> future step index, as the model's test metrics."""
        self.horizons = list(steps)
        self.shift = CounterfactualShift(steps[self.horizons[-1]])
        self.worlds = {
            world: TrajectoryMetrics({"breakdown": DisplacementBreakdown(steps)}, protocol, rule)
            for world in ("factual", "counterfactual")
        }

    def update(self, factual: WorldPrediction, counterfactual: WorldPrediction, relation: Tensor) -> None:
        """relation (B,): the factual sample's relation to the ego, for both worlds."""
        self.shift.update(factual.pred, counterfactual.pred, factual.fut, counterfactual.fut, relation)
        for world, seen in (("factual", factual), ("counterfactual", counterfactual)):
            groups = breakdown_groups(seen.lat_label, seen.lon_label, relation)  # (B, G)
            self.worlds[world].update(seen.pred, seen.fut, seen.probs, groups=groups)

    def shifts(self, factual: WorldPrediction, counterfactual: WorldPrediction) -> tuple[Tensor, Tensor]:
        """(true (B, 2), predicted (B, 2)) endpoint shifts of a batch, as `shift` measures them."""
        return endpoint_shifts(
            factual.pred, counterfactual.pred, factual.fut, counterfactual.fut, self.shift.step
        )

    def compute(self, lateral: bool) -> dict[str, Any]:
        """{"all": G, "by_relation": {relation: G}}, G = {samples, SHIFT_KEYS (longitudinal),
        the lateral_ ones if `lateral`, rmse_counterfactual, rmse_factual: {horizon: m}}; null
        (None) where a group has no pairs."""
        shifts = self.shift.compute()
        rmse = {world: metrics["breakdown"].compute() for world, metrics in self.worlds.items()}
        groups: dict[str, dict[str, Any]] = {}
        for group, values in shifts.items():
            name = group if group == ALL else f"by_relation/{group}"
            entry: dict[str, Any] = {"samples": int(values.pop("samples"))}
            entry.update(
                {k: _number(v) for k, v in values.items() if lateral or not k.startswith("lateral_")}
            )
            for world in ("counterfactual", "factual"):
                entry[f"rmse_{world}"] = {
                    h: _number(rmse[world][f"{name}/2d/rmse_{h}"]) for h in self.horizons
                }
            groups[group] = entry
        every = groups.pop(ALL)
        return {**every, "by_relation": groups}


def _number(value: Tensor) -> float | None:
    number = float(value)
    return None if np.isnan(number) else number


@dataclass
class ShiftPoints:
    """Per pair, the longitudinal endpoint shifts of the figure and of counterfactual_pairs.csv
    (m), in pair order, with the pair's manifest scene and target id."""

    intervention: list[str]
    relation: np.ndarray  # (n,) int64 RELATION_NAMES index
    true_m: np.ndarray  # (n,)
    pred_m: np.ndarray  # (n,)
    scene: np.ndarray  # (n,) int64 manifest scene
    target_id: np.ndarray  # (n,) int64
