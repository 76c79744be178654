"""Breakdown of the selected trajectory's error: per axis, per manoeuvre class, per relation to the ego.

The selection is the collection's (full 2-D ADE for best-of-k); this metric only splits the
error of the trajectory it chose: the 2-D error, its lateral (x) and longitudinal (y) parts, and
by sample group. Beside them, labelled as an oracle, the lateral best-of-k: per sample the mode
with the lowest lateral ADE over the full horizon, whatever the protocol chose.
"""

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor
from torchmetrics import Metric

from epn_lightning.data.maneuvers import LATERAL_NAMES, LONGITUDINAL_NAMES
from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.metrics.names import AXES, GROUPS
from epn_lightning.metrics.names import LATERAL_ORACLE_LABEL as LATERAL_ORACLE_LABEL
from epn_lightning.metrics.names import QUANTITIES as QUANTITIES
from epn_lightning.metrics.selection import Selection, ade_upto, fde_at


def breakdown_groups(lat_label: Tensor, lon_label: Tensor, relation: Tensor) -> Tensor:
    """(B,) labels -> (B, G) bool membership of GROUPS (every sample is in "all")."""
    lateral = lat_label.unsqueeze(1) == torch.arange(len(LATERAL_NAMES), device=lat_label.device)  # (B, 3)
    longitudinal = lon_label.unsqueeze(1) == torch.arange(len(LONGITUDINAL_NAMES), device=lon_label.device)
    relations = relation.unsqueeze(1) == torch.arange(len(RELATION_NAMES), device=relation.device)  # (B, 4)
    every = torch.ones_like(lateral[:, :1])  # (B, 1)
    change = (lat_label != 0).unsqueeze(1)  # (B, 1)
    return torch.cat([every, lateral, longitudinal, change, relations], dim=1)  # (B, G)


def axis_errors(selection: Selection) -> Tensor:
    """(B, A, T) per-step errors for AXES."""
    diff = selection.selected - selection.target  # (B, T, 2)
    lateral_all = (selection.pred[..., 0] - selection.target[:, None, :, 0]).abs()  # (B, K, T)
    best = ade_upto(lateral_all, lateral_all.shape[-1] - 1).argmin(dim=1)  # (B,)
    oracle = lateral_all[torch.arange(best.shape[0], device=best.device), best]  # (B, T)
    return torch.stack([selection.errors, diff[..., 0].abs(), diff[..., 1].abs(), oracle], dim=1)


class DisplacementBreakdown(Metric):
    """RMSE / ADE / FDE per group, axis and horizon, from sums and counts (dist_reduce_fx="sum").

    Needs `Selection.groups` (B, G) from `breakdown_groups`. `compute` returns flat values
    `"<group>/<axis>/<quantity>_<horizon>"` and `"<group>/samples"`; an empty group gives NaN.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    def __init__(self, steps: Mapping[str, int], **kwargs: Any) -> None:
        """`steps`: horizon key ("1s") -> future step index."""
        super().__init__(**kwargs)
        self.horizons = list(steps)
        self.steps = list(steps.values())
        shape = (len(GROUPS), len(AXES), len(self.steps))
        for name in ("sum_squared_error", "sum_ade", "sum_fde"):
            self.add_state(name, default=torch.zeros(shape), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros(len(GROUPS), dtype=torch.long), dist_reduce_fx="sum")

    def update(self, selection: Selection) -> None:
        if selection.groups is None:
            raise ValueError("the breakdown needs sample groups: pass groups=breakdown_groups(...)")
        errors = axis_errors(selection)  # (B, A, T)
        fde = torch.stack([fde_at(errors, s) for s in self.steps], dim=-1)  # (B, A, H)
        ade = torch.stack([ade_upto(errors, s) for s in self.steps], dim=-1)  # (B, A, H)
        member = selection.groups.to(errors.dtype)  # (B, G)
        self.sum_squared_error += torch.einsum("bg,bah->gah", member, fde.square())
        self.sum_ade += torch.einsum("bg,bah->gah", member, ade)
        self.sum_fde += torch.einsum("bg,bah->gah", member, fde)
        self.count += selection.groups.sum(dim=0)

    def compute(self) -> dict[str, Tensor]:
        n = self.count.to(self.sum_ade.dtype)[:, None, None]  # (G, 1, 1)
        values = {
            "rmse": torch.sqrt(self.sum_squared_error / n),
            "ade": self.sum_ade / n,
            "fde": self.sum_fde / n,
        }  # each (G, A, H)
        out: dict[str, Tensor] = {}
        for g, group in enumerate(GROUPS):
            out[f"{group}/samples"] = self.count[g].to(self.sum_ade.dtype)  # float: Lightning logs floats
            for a, axis in enumerate(AXES):
                for quantity, table in values.items():
                    for h, horizon in enumerate(self.horizons):
                        out[f"{group}/{axis}/{quantity}_{horizon}"] = table[g, a, h]
        return out
