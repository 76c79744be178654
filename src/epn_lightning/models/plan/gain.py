"""A learned plan gain on the trajectory prior (`model.net.plan_gain`, ours).

The ego's longitudinal deviation from its own constant velocity, d(h) (`ego_deviation`), is what
only the plan tells. Newell's car-following model says a follower repeats it a delay later; the
data may also link other targets to it (a wave that reaches the ego and the target). The gain
adds to the prior's longitudinal part

    g0(enc)[h] * d(h) + g1(enc)[h] * d(h - delay)      (d = 0 before the plan starts)

with per-sample, per-step gains from a small MLP of enc, so the network decides for whom the
plan counts and how much. It starts at zero (the last layer is zero-initialised), so an
untrained gain leaves the prior as it was, and it is linear in the plan, so a plan unlike any in
training (a hard brake) moves the prediction in proportion rather than saturating.
"""

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from epn_lightning.models.plan.frames import ego_deviation

LONGITUDINAL: int = 1
"""Index of the longitudinal coordinate in (lateral, longitudinal) positions."""


def delayed(series: Tensor, steps: int) -> Tensor:
    """series[:, h - steps], 0 where h < steps: (B, T) -> (B, T)."""
    if steps == 0:
        return series
    return F.pad(series, (steps, 0))[:, : series.shape[1]]


class PlanGain(nn.Module):
    """(enc (B, E), plan (B, Tf, 2)) -> the prior's addition (B, 1, Tf, 2), plan and output in
    the same units; only the longitudinal coordinate is non-zero."""

    def __init__(
        self,
        enc_size: int,
        future_steps: int,
        delay_steps: int,
        hidden: int,
        slope: float,
        instant: bool = True,
    ):
        """`instant=False`: only the delayed term g1 d(h - delay), so step h reads the plan at
        h - delay and earlier (time-causal with that delay)."""
        super().__init__()
        self.future_steps = future_steps
        self.delay_steps = delay_steps
        self.instant = instant
        last = nn.Linear(hidden, (2 if instant else 1) * future_steps)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.gains = nn.Sequential(nn.Linear(enc_size, hidden), nn.LeakyReLU(slope), last)

    def forward(self, enc: Tensor, plan: Tensor, reacting: Tensor | None = None) -> Tensor:
        """`reacting` (B, Tf) bool: the deviation counts only from the steps where the target
        can react (time_causal, `reacts_by_step`); None: at every step."""
        dev = ego_deviation(plan)[..., LONGITUDINAL]  # (B, Tf)
        if reacting is not None:
            dev = dev * reacting.to(dev.dtype)
        lagged = delayed(dev, self.delay_steps)  # (B, Tf)
        if self.instant:
            gains = self.gains(enc).view(-1, 2, self.future_steps)  # (B, 2, Tf)
            longitudinal = gains[:, 0] * dev + gains[:, 1] * lagged  # (B, Tf)
        else:
            longitudinal = self.gains(enc) * lagged  # (B, Tf)
        added = torch.stack([torch.zeros_like(longitudinal), longitudinal], dim=-1)  # (B, Tf, 2)
        return added.unsqueeze(1)  # (B, 1, Tf, 2)
