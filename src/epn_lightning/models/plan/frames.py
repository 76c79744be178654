"""The frame of the plan positions the plan LSTM reads (`net.plan_frame`)."""

import torch
from torch import Tensor


def ego_deviation(plan: Tensor) -> Tensor:
    """The ego's deviation from the constant velocity of its first planned step:
    plan[h] - plan[0] - h (plan[1] - plan[0]); (B, Tf, 2) -> (B, Tf, 2), 0 at h = 0 and 1."""
    h = torch.arange(plan.shape[1], device=plan.device, dtype=plan.dtype).view(1, -1, 1)  # (1, Tf, 1)
    return plan - plan[:, :1] - h * (plan[:, 1:2] - plan[:, :1])


def plan_in_frame(frame: str, plan: Tensor, prior: Tensor) -> Tensor:
    """The plan (B, Tf, 2), target-relative, as the plan LSTM sees it:

    - target (paper): relative to the target at t, as given;
    - residual: relative to the trajectory prior (B, 1, Tf, 2) the decoders add to: for the ego
      ahead, the gap the target would have to it if it kept its own velocity, step by step;
    - ego_deviation: the ego's deviation from its own constant velocity (`ego_deviation`); 0 for
      an ego that keeps its speed and lane.
    """
    if frame == "target":
        return plan
    if frame == "ego_deviation":
        return ego_deviation(plan)
    if frame == "residual":
        return plan - prior[:, 0]
    raise ValueError(f"unknown plan frame {frame!r}")
