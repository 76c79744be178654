"""Who is conditioned on the ego's plan (`net.plan_conditioning`).

- paper: every target sees the plan;
- causal: only a target that can react to it (`reacts_to_plan`: the ego is ahead of it at t and
  the plan enters its lane) sees the plan; every other target sees the ego's constant-velocity
  extrapolation, what its history already says. A what-if plan then moves only the vehicles that
  can react to it.
- time_causal: the same decision step by step (`reacts_by_step`: the plan has entered the
  target's lane by step h), so that it reads no step of the plan after h (models/plan/path.py).
"""

from typing import Final

import torch
from torch import Tensor

from epn_lightning.extrapolation import constant_velocity
from epn_lightning.plans import LANE_WIDTH_M

REACTION_GATE_M: Final[float] = LANE_WIDTH_M / 2
"""A target can react to the ego's plan only if the plan passes within this of its lateral
position at t (half a lane: its own lane), ahead of it (`reacts_to_plan`)."""


def reacts_to_plan(plan: Tensor, ego_hist: Tensor, gate: float) -> Tensor:
    """(B,) bool: the target can react to the ego's plan (B, Tf, 2): the ego is ahead of it at t
    (ego_hist (B, Th, 2), target-relative) and the plan comes within `gate` of the target's
    lateral position at t at some step (its lane). Vehicles ahead of the ego, and those behind
    it in lanes the plan does not enter, do not react to what the ego will do."""
    return reacts_by_step(plan, ego_hist, gate)[:, -1]  # entered by the last step: at any step


def reacts_by_step(plan: Tensor, ego_hist: Tensor, gate: float) -> Tensor:
    """(B, Tf) bool: `reacts_to_plan` decided step by step, from the plan up to that step only:
    the ego is ahead of the target at t and the plan has come within `gate` of its lateral
    position at t by step h (time_causal conditioning)."""
    ahead = ego_hist[:, -1, 1] > 0  # (B,)
    entered = (plan[..., 0].abs() < gate).int().cummax(dim=1).values.bool()  # (B, Tf)
    return ahead.unsqueeze(1) & entered


def cut_in_steps(entered: Tensor) -> Tensor:
    """(B, Tf) bool: the steps from which the plan has entered the target's lane (`entered`,
    `reacts_by_step`) when it was not in that lane at its first step: a cut-in ahead of the
    target (`model.net.plan_gain_cut_in`). A follower of the ego in its lane has none."""
    return entered & ~entered[:, :1]


def causal_plan(plan: Tensor, ego_hist: Tensor, gate: float) -> Tensor:
    """The plan each target is conditioned on (B, Tf, 2) under causal conditioning: the plan for
    a target that can react to it (`reacts_to_plan`), the ego's constant-velocity extrapolation
    (what its history already says) for every other target."""
    reacts = reacts_to_plan(plan, ego_hist, gate).view(-1, 1, 1)  # (B, 1, 1)
    return torch.where(reacts, plan, constant_velocity(ego_hist, plan.shape[1]))
