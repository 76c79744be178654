"""Ego plans at evaluation: what the model is told the ego will do (`epn-eval plan=...`).

recorded: the ego's ground-truth future (the paper's plan). constant_velocity: the ego's last
history displacement extrapolated (extrapolation.py, as the constant-velocity baseline, on
batch.ego_hist).
brake: from the ego's current speed, BRAKE_DECEL_MPS2 to standstill, along its recorded path
(the polyline from its position at t through the recorded plan; where the path is shorter than
the braking distance, the plan stops at its end). Positions in metres, as the batch.
"""

from dataclasses import replace
from typing import Final

import torch
from torch import Tensor

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.extrapolation import constant_velocity

PLANS: Final[tuple[str, ...]] = ("recorded", "constant_velocity", "brake")
BRAKE_DECEL_MPS2: Final[float] = 3.0


def check_plan(plan: str) -> str:
    if plan not in PLANS:
        raise ValueError(f"unknown plan {plan!r}; expected one of {PLANS}")
    return plan


def constant_velocity_plan(ego_hist: Tensor, future_steps: int) -> Tensor:
    """ego_hist (B, Th, 2) -> (B, Tf, 2): x_t + tau (x_t - x_{t-1}), tau = 1..Tf."""
    return constant_velocity(ego_hist, future_steps)


def braking_distance(speed: Tensor, future_steps: int, rate_hz: float, decel: float) -> Tensor:
    """Distance travelled (B, Tf) at steps 1..Tf braking at `decel` from speed (B,) to standstill."""
    tau = torch.arange(1, future_steps + 1, device=speed.device, dtype=speed.dtype) / rate_hz  # (Tf,)
    v = speed.clamp(min=0.0).unsqueeze(1)  # (B, 1)
    moving = v * tau - 0.5 * decel * tau.square()  # (B, Tf)
    stopped = v.square() / (2.0 * decel)  # (B, 1)
    return torch.where(tau < v / decel, moving, stopped)


def along_path(path: Tensor, distance: Tensor) -> Tensor:
    """Points (B, T, 2) at arc lengths distance (B, T) along polylines path (B, P, 2), clamped to its end."""
    segment = torch.linalg.vector_norm(path[:, 1:] - path[:, :-1], dim=-1)  # (B, P-1)
    arc = torch.cat([segment.new_zeros(segment.shape[0], 1), segment.cumsum(dim=1)], dim=1)  # (B, P)
    distance = torch.minimum(distance, arc[:, -1:])  # (B, T)
    index = (torch.searchsorted(arc.contiguous(), distance.contiguous(), right=True) - 1).clamp(
        0, segment.shape[1] - 1
    )  # (B, T)
    length = segment.gather(1, index)  # (B, T)
    start = arc.gather(1, index)  # (B, T)
    fraction = torch.where(length > 0, (distance - start) / length.clamp(min=1e-9), 0.0).clamp(0.0, 1.0)
    index2 = index.unsqueeze(-1).expand(-1, -1, 2)  # (B, T, 2)
    first, second = path.gather(1, index2), path.gather(1, index2 + 1)  # (B, T, 2)
    return first + fraction.unsqueeze(-1) * (second - first)


def braking_plan(
    ego_hist: Tensor, plan: Tensor, ego_speed: Tensor, rate_hz: float, decel: float = BRAKE_DECEL_MPS2
) -> Tensor:
    """(B, Tf, 2): the ego braking at `decel` from ego_speed (B,) along [ego_hist[:, -1], plan]."""
    path = torch.cat([ego_hist[:, -1:], plan], dim=1)  # (B, Tf+1, 2)
    return along_path(path, braking_distance(ego_speed, plan.shape[1], rate_hz, decel))


def apply_plan(batch: TrajectoryBatch, plan: str, rate_hz: float) -> TrajectoryBatch:
    """The batch with its plan replaced by the named one (`recorded` returns the batch itself)."""
    check_plan(plan)
    if plan == "recorded":
        return batch
    if plan == "constant_velocity":
        return replace(batch, plan=constant_velocity_plan(batch.ego_hist, batch.plan.shape[1]))
    return replace(batch, plan=braking_plan(batch.ego_hist, batch.plan, batch.ego_speed, rate_hz))
