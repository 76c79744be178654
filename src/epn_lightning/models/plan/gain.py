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

With `model.net.plan_gain_signal=newell` the delayed term reads, instead of d(h - delay), the
shift n(h) that Newell's car-following model gives the target under the plan against under the
ego's constant velocity (`newell.newell_reaction`): 0 for a target that the ego, ahead, does not
hold back under either (a long gap), the delayed deviation for one it holds under both, a
slowdown behind a close cut-in. The gain then scales a physical reaction rather than find who
reacts from enc. `both` keeps the delayed deviation and adds gN(enc)[h] n(h), so the gain can
weigh the two per target.

With `model.net.plan_gain_cut_in` a third term, g2(enc)[h] * c(h - delay), adds a learnt
reaction to a lane change: c is 1 from the step by which the plan has entered the target's lane
when it was not there at the plan's first step (a cut-in ahead of the target), else 0.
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


def zero_started_mlp(in_size: int, hidden: int, out_size: int, slope: float) -> nn.Sequential:
    """Linear, LeakyReLU, Linear whose last layer starts at zero, so the untrained output is 0
    for every input: what a learnt correction to a physical or neutral start needs."""
    last = nn.Linear(hidden, out_size)
    nn.init.zeros_(last.weight)
    nn.init.zeros_(last.bias)
    return nn.Sequential(nn.Linear(in_size, hidden), nn.LeakyReLU(slope), last)


def longitudinal_addition(longitudinal: Tensor) -> Tensor:
    """An addition to the trajectory prior that moves only the longitudinal coordinate:
    (B, Tf) -> (B, 1, Tf, 2)."""
    return torch.stack([torch.zeros_like(longitudinal), longitudinal], dim=-1).unsqueeze(1)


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
        cut_in: bool = False,
        signal: str = "deviation",
    ):
        """`instant=False`: no term g0 d(h), so step h reads the plan at h - delay and earlier
        (time-causal with that delay). `cut_in`: also g2 c(h - delay). `signal`
        (`net.plan_gain_signal`): the delayed terms, g1 d(h - delay) (deviation), gN n(h) with
        Newell's reaction n given to `forward` (newell), or both."""
        super().__init__()
        self.future_steps = future_steps
        self.delay_steps = delay_steps
        self.instant = instant
        self.cut_in = cut_in
        self.delayed_deviation = signal in ("deviation", "both")
        self.newell = signal in ("newell", "both")
        # gains per step, in this order: [g0,] [g1,] [gN,] [g2]
        self.terms = int(instant) + int(self.delayed_deviation) + int(self.newell) + int(cut_in)
        self.gains = zero_started_mlp(enc_size, hidden, self.terms * future_steps, slope)

    def forward(
        self,
        enc: Tensor,
        plan: Tensor,
        reacting: Tensor | None = None,
        cut_in: Tensor | None = None,
        reaction: Tensor | None = None,
    ) -> Tensor:
        """`reacting` (B, Tf) bool: the deviation counts only from the steps where the target
        can react (time_causal, `reacts_by_step`); None: at every step. `cut_in` (B, Tf) bool:
        c of the cut-in term (`cut_in_steps`), required exactly when the gain has that term.
        `reaction` (B, Tf): Newell's n(h) (`newell_reaction`), required exactly when `newell`."""
        if (cut_in is None) == self.cut_in:
            raise ValueError("PlanGain: cut_in steps are required exactly when the gain has the cut-in term")
        if (reaction is None) == self.newell:
            raise ValueError("PlanGain: Newell's reaction is required exactly when the gain reads it")
        dev = ego_deviation(plan)[..., LONGITUDINAL]  # (B, Tf)
        if reacting is not None:
            dev = dev * reacting.to(dev.dtype)
        inputs = [dev] if self.instant else []
        if self.delayed_deviation:
            inputs.append(delayed(dev, self.delay_steps))
        if reaction is not None:
            inputs.append(reaction)
        if cut_in is not None:
            inputs.append(delayed(cut_in.to(dev.dtype), self.delay_steps))
        gains = self.gains(enc).view(-1, self.terms, self.future_steps)  # (B, terms, Tf)
        longitudinal = (gains * torch.stack(inputs, dim=1)).sum(dim=1)  # (B, Tf)
        return longitudinal_addition(longitudinal)  # (B, 1, Tf, 2)
