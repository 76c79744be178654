"""Trajectory priors: the rules EPN's decoders add their output to (`net.cv_residual`,
`net.residual_prior`), also the constant-velocity baseline. No parameters."""

import torch
from torch import Tensor, nn

from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models.plan.newell import NewellPrior


class ConstantVelocity(nn.Module):
    """Extrapolate the last history displacement: y_tau = x_t + tau * (x_t - x_{t-1}), tau = 1..T_f.

    No parameters; hist (B, T_h, 2) -> (B, 1, T_f, 2) (one mode).
    """

    def __init__(self, future_steps: int = 25):
        super().__init__()
        self.future_steps = future_steps

    def forward(self, hist: Tensor) -> Tensor:
        return constant_velocity(hist, self.future_steps).unsqueeze(1)  # (B, 1, T_f, 2)


def least_squares_step(hist: Tensor, points: int) -> Tensor:
    """Displacement per step (B, 2): least-squares slope of the last `points` positions of hist (B, Th, 2)."""
    window = hist[:, -points:]  # (B, n, 2)
    n = window.shape[1]
    if n < 2:
        raise ValueError(f"a least-squares velocity needs at least 2 positions, got {n}")
    tau = torch.arange(n, device=hist.device, dtype=hist.dtype) - (n - 1) / 2  # (n,) centred times
    centred = window - window.mean(dim=1, keepdim=True)  # (B, n, 2)
    return (tau.view(1, -1, 1) * centred).sum(dim=1) / tau.square().sum()  # (B, 2)


def damped_lateral(step_x: Tensor, future_steps: int, decay_steps: float) -> Tensor:
    """Lateral displacement (B, T_f) from x_t of a lateral velocity `step_x` (B,) per step that
    decays exponentially with time constant `decay_steps`: v * tau * (1 - exp(-h / tau)) at
    h = 1..T_f; 0 (the lateral position held) for tau = 0."""
    if decay_steps < 0:
        raise ValueError(f"the lateral decay must be >= 0 steps, got {decay_steps}")
    if decay_steps == 0:
        return step_x.new_zeros(step_x.shape[0], future_steps)
    h = torch.arange(1, future_steps + 1, device=step_x.device, dtype=step_x.dtype)  # (T_f,)
    reach = decay_steps * -torch.expm1(-h / decay_steps)  # (T_f,) steps of velocity covered by h
    return step_x.unsqueeze(1) * reach.unsqueeze(0)  # (B, T_f)


class SmoothedVelocity(nn.Module):
    """From x_t, the least-squares velocity of the last `fit_steps` points (1 s at 5 Hz for 5).
    Laterally that velocity is kept (`lateral_decay_steps` None, `smoothed`) or decays with time
    constant `lateral_decay_steps` (`damped_lateral`; 0: the lateral position stays at x_t's, lane
    keeping). No parameters; hist (B, T_h, 2) -> (B, 1, T_f, 2)."""

    def __init__(self, future_steps: int = 25, fit_steps: int = 5, lateral_decay_steps: float | None = None):
        super().__init__()
        self.future_steps = future_steps
        self.fit_steps = fit_steps
        self.lateral_decay_steps = lateral_decay_steps

    def forward(self, hist: Tensor) -> Tensor:
        step = least_squares_step(hist, min(self.fit_steps, hist.shape[1]))  # (B, 2)
        tau = torch.arange(1, self.future_steps + 1, device=hist.device, dtype=hist.dtype)  # (T_f,)
        pred = hist[:, -1:, :] + tau.view(1, -1, 1) * step.unsqueeze(1)  # (B, T_f, 2)
        if self.lateral_decay_steps is not None:
            lateral = damped_lateral(step[:, 0], self.future_steps, self.lateral_decay_steps)  # (B, T_f)
            pred = torch.stack([hist[:, -1:, 0] + lateral, pred[..., 1]], dim=-1)  # (B, T_f, 2)
        return pred.unsqueeze(1)  # (B, 1, T_f, 2)


PLAN_PRIORS: tuple[str, ...] = ("newell",)
"""Residual priors that read the ego's plan (their modules have `reads_plan = True`)."""


def residual_prior(
    kind: str,
    future_steps: int,
    fit_steps: int = 5,
    newell_delay_steps: int = 5,
    lateral_decay_steps: float = 0.0,
    follower_gate_lateral: float | None = None,
) -> nn.Module:
    """The trajectory EPN's decoders add their output to: constant_velocity (last step),
    smoothed (least-squares velocity over fit_steps), lane_keeping (smoothed, the lateral velocity
    decaying with time constant `lateral_decay_steps`, 0 = lateral position held) or newell (lane
    keeping; a follower less than `follower_gate_lateral` beside the ego repeats the ego's plan
    `newell_delay_steps` later, `NewellPrior`). All but newell map hist (B, T_h, 2) -> (B, 1, T_f, 2)."""
    if kind == "constant_velocity":
        return ConstantVelocity(future_steps)
    if kind == "smoothed":
        return SmoothedVelocity(future_steps, fit_steps)
    if kind == "lane_keeping":
        return SmoothedVelocity(future_steps, fit_steps, lateral_decay_steps)
    if kind == "newell":
        lane_keeping = SmoothedVelocity(future_steps, fit_steps, lateral_decay_steps)
        return NewellPrior(lane_keeping, newell_delay_steps, follower_gate_lateral)
    raise ValueError(f"unknown residual prior {kind!r}")
