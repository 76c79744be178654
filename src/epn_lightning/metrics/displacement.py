"""torchmetrics displacement metrics (RMSE / ADE / FDE per horizon, miss rate, sample count).

The collection (`TrajectoryMetrics`) selects one trajectory per sample once per batch
(`select_batch`) and hands that `Selection` to every metric; each keeps only sums and counts
(`dist_reduce_fx="sum"`), so values are identical on one process and under DDP.
"""

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric, MetricCollection

from epn_lightning import units
from epn_lightning.metrics.breakdown import DisplacementBreakdown
from epn_lightning.metrics.names import horizon_key as horizon_key
from epn_lightning.metrics.selection import (
    Protocol,
    Rule,
    Selection,
    ade_upto,
    fde_at,
    select_batch,
)


class _TrajectoryMetric(Metric):
    """Base: reads one batch's `Selection` (selected once for the whole collection)."""

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def _add_sum_state(self, name: str) -> None:
        self.add_state(name, default=torch.tensor(0.0), dist_reduce_fx="sum")

    def _add_count_state(self) -> None:
        self.add_state("count", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")


class _StepMetric(_TrajectoryMetric):
    def __init__(self, step: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if step < 0:
            raise ValueError(f"step must be a non-negative future index, got {step}")
        self.step = step

    def _step_errors(self, selection: Selection) -> Tensor:
        errors = selection.errors  # (B, T)
        if self.step >= errors.shape[-1]:
            raise ValueError(f"step {self.step} is beyond the {errors.shape[-1]} future steps")
        return errors


class RMSE(_StepMetric):
    """sqrt(Σ_i ‖ŷ_i,h − y_i,h‖² / N), pooled over samples."""

    def __init__(self, step: int, **kwargs: Any) -> None:
        super().__init__(step, **kwargs)
        self._add_sum_state("sum_squared_error")
        self._add_count_state()

    def update(self, selection: Selection) -> None:
        errors = self._step_errors(selection)  # (B, T)
        self.sum_squared_error += fde_at(errors, self.step).square().sum()
        self.count += errors.shape[0]

    def compute(self) -> Tensor:
        return torch.sqrt(self.sum_squared_error / self.count)


class ADE(_StepMetric):
    """(1/N) Σ_i mean over steps 0..h of ‖ŷ_i,t − y_i,t‖."""

    def __init__(self, step: int, **kwargs: Any) -> None:
        super().__init__(step, **kwargs)
        self._add_sum_state("sum_ade")
        self._add_count_state()

    def update(self, selection: Selection) -> None:
        errors = self._step_errors(selection)  # (B, T)
        self.sum_ade += ade_upto(errors, self.step).sum()
        self.count += errors.shape[0]

    def compute(self) -> Tensor:
        return self.sum_ade / self.count


class FDE(_StepMetric):
    """(1/N) Σ_i ‖ŷ_i,h − y_i,h‖."""

    def __init__(self, step: int, **kwargs: Any) -> None:
        super().__init__(step, **kwargs)
        self._add_sum_state("sum_fde")
        self._add_count_state()

    def update(self, selection: Selection) -> None:
        errors = self._step_errors(selection)  # (B, T)
        self.sum_fde += fde_at(errors, self.step).sum()
        self.count += errors.shape[0]

    def compute(self) -> Tensor:
        return self.sum_fde / self.count


class MissRate(_StepMetric):
    """Fraction of samples whose error at `step` exceeds `threshold` metres."""

    def __init__(self, step: int, threshold: float = units.MISS_THRESHOLD_M, **kwargs: Any) -> None:
        super().__init__(step, **kwargs)
        self.threshold = threshold
        self._add_sum_state("misses")
        self._add_count_state()

    def update(self, selection: Selection) -> None:
        errors = self._step_errors(selection)  # (B, T)
        self.misses += (fde_at(errors, self.step) > self.threshold).sum()
        self.count += errors.shape[0]

    def compute(self) -> Tensor:
        return self.misses / self.count


class EndpointSpread(_TrajectoryMetric):
    """Mean over samples of the RMS distance (m) of the K predicted endpoints from their mean.

    0 for a unimodal prediction. A CVAE whose latent is ignored (posterior collapse) gives k
    nearly equal endpoints and a spread near 0, which makes best-of-k no better than one guess.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._add_sum_state("sum_spread")
        self._add_count_state()

    def update(self, selection: Selection) -> None:
        endpoints = selection.pred[:, :, -1]  # (B, K, 2)
        offsets = endpoints - endpoints.mean(dim=1, keepdim=True)  # (B, K, 2)
        self.sum_spread += offsets.square().sum(dim=-1).mean(dim=1).sqrt().sum()
        self.count += endpoints.shape[0]

    def compute(self) -> Tensor:
        return self.sum_spread / self.count


class SampleCount(_TrajectoryMetric):
    """Number of evaluated samples N."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._add_count_state()

    def update(self, selection: Selection) -> None:
        self.count += selection.target.shape[0]

    def compute(self) -> Tensor:
        return self.count.clone()


class TrajectoryMetrics(MetricCollection):
    """A MetricCollection that selects one trajectory per sample once per batch (`select_batch`)
    and passes that `Selection` to every member's `update`."""

    def __init__(
        self, metrics: dict[str, Metric], protocol: Protocol, rule: Rule, prefix: str | None = None
    ) -> None:
        super().__init__(metrics, prefix=prefix, compute_groups=False)
        self.protocol = protocol
        self.rule = rule

    def update(  # type: ignore[override]
        self, pred: Tensor, target: Tensor, probs: Tensor | None = None, groups: Tensor | None = None
    ) -> None:
        """pred (B, K, T, 2) | (B, T, 2), target (B, T, 2), probs (B, K), groups (B, G) bool."""
        super().update(select_batch(pred, target, probs, self.protocol, self.rule, groups))

    def loggable(self) -> dict[str, Metric]:
        """Prefixed name -> member with one value (what Lightning logs per batch); not the breakdown."""
        return {
            str(name): metric
            for name, metric in self.items(keep_base=False)
            if not isinstance(metric, DisplacementBreakdown)
        }

    def breakdown_values(self) -> dict[str, Tensor]:
        """The breakdown's values as `<prefix>breakdown/<group>/...` (synchronised), {} without one."""
        found = [
            (str(name), m) for name, m in self.items(keep_base=False) if isinstance(m, DisplacementBreakdown)
        ]
        return {f"{name}/{key}": value for name, metric in found for key, value in metric.compute().items()}


def trajectory_metrics(
    protocol: Protocol = "best_of_k",
    rule: Rule = "ade",
    horizons_s: Sequence[float] = units.HORIZONS_S,
    rate_hz: float = units.SAMPLE_RATE_HZ,
    miss_threshold_m: float = units.MISS_THRESHOLD_M,
    prefix: str | None = None,
    breakdown: bool = False,
) -> TrajectoryMetrics:
    """`rmse_1s..`, `ade_1s..`, `fde_1s..`, `miss_rate` (at the last horizon), `endpoint_spread`, `samples`;
    with `breakdown`, also `breakdown` (DisplacementBreakdown: update then needs `groups`).

    Compute groups are off: metrics of one kind share state names, and grouping by equal
    states after the first batch could merge metrics of different horizons.
    """
    if not horizons_s:
        raise ValueError("horizons_s must name at least one horizon")
    steps = {horizon_key(h): units.horizon_step(h, rate_hz) for h in horizons_s}
    metrics: dict[str, Metric] = {}
    for name, cls in (("rmse", RMSE), ("ade", ADE), ("fde", FDE)):
        metrics.update({f"{name}_{key}": cls(step) for key, step in steps.items()})
    metrics["miss_rate"] = MissRate(steps[horizon_key(max(horizons_s))], miss_threshold_m)
    metrics["endpoint_spread"] = EndpointSpread()
    metrics["samples"] = SampleCount()
    if breakdown:
        metrics["breakdown"] = DisplacementBreakdown(steps)
    return TrajectoryMetrics(metrics, protocol, rule, prefix=prefix)
