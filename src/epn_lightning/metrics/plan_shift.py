"""How far a changed ego plan moves the predicted endpoints, per relation to the ego."""

from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from epn_lightning.data.relations import RELATION_NAMES


class PlanShift(Metric):
    """Mean over samples of the longitudinal shift (m) of the predicted position at `step`, mean
    over modes, under a changed plan against the recorded one; per relation (RELATION_NAMES).
    Negative = the prediction moves back. An empty relation gives NaN."""

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    def __init__(self, step: int, horizon: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.step = step
        self.horizon = horizon
        self.add_state("sum_shift", default=torch.zeros(len(RELATION_NAMES)), dist_reduce_fx="sum")
        self.add_state(
            "count", default=torch.zeros(len(RELATION_NAMES), dtype=torch.long), dist_reduce_fx="sum"
        )

    def update(self, pred: Tensor, reference: Tensor, relation: Tensor) -> None:
        """pred, reference (B, K, T, 2) under the changed and the recorded plan; relation (B,)."""
        shift = (pred.detach()[:, :, self.step, 1] - reference.detach()[:, :, self.step, 1]).mean(
            dim=1
        )  # (B,)
        self.sum_shift += torch.zeros_like(self.sum_shift).index_add_(
            0, relation, shift.to(self.sum_shift.dtype)
        )
        self.count += torch.bincount(relation, minlength=len(RELATION_NAMES))

    def compute(self) -> dict[str, Tensor]:
        mean = self.sum_shift / self.count.to(self.sum_shift.dtype)  # (R,)
        return {f"{name}/longitudinal_{self.horizon}": mean[i] for i, name in enumerate(RELATION_NAMES)}
