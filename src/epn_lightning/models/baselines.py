"""Baselines without learning, also the trajectories EPN's decoders add their output to (net.cv_residual)."""

import torch
from torch import Tensor, nn


class ConstantVelocity(nn.Module):
    """Extrapolate the last history displacement: y_tau = x_t + tau * (x_t - x_{t-1}), tau = 1..T_f.

    No parameters; hist (B, T_h, 2) -> (B, 1, T_f, 2) (one mode).
    """

    def __init__(self, future_steps: int = 25):
        super().__init__()
        self.future_steps = future_steps

    def forward(self, hist: Tensor) -> Tensor:
        step = hist[:, -1] - hist[:, -2]  # (B, 2) displacement per sample interval
        tau = torch.arange(1, self.future_steps + 1, device=hist.device, dtype=hist.dtype)  # (T_f,)
        pred = hist[:, -1:, :] + tau.view(1, -1, 1) * step.unsqueeze(1)  # (B, T_f, 2)
        return pred.unsqueeze(1)  # (B, 1, T_f, 2)


def least_squares_step(hist: Tensor, fit_steps: int) -> Tensor:
    """Slope per sample interval of the least-squares line through the last `fit_steps` points:
    hist (B, T_h, 2) -> (B, 2). Equals x_t - x_{t-1} for fit_steps = 2."""
    points = hist[:, -fit_steps:]  # (B, n, 2)
    t = torch.arange(fit_steps, device=hist.device, dtype=hist.dtype)
    t = t - t.mean()  # (n,)
    centred = points - points.mean(dim=1, keepdim=True)  # (B, n, 2)
    return (t.view(1, -1, 1) * centred).sum(dim=1) / t.square().sum()  # (B, 2)


class SmoothedVelocity(nn.Module):
    """From x_t, the least-squares velocity of the last `fit_steps` points (1 s at 5 Hz for 5);
    with `hold_lateral` the lateral position stays at x_t's (lane keeping). No parameters;
    hist (B, T_h, 2) -> (B, 1, T_f, 2)."""

    def __init__(self, future_steps: int = 25, fit_steps: int = 5, hold_lateral: bool = False):
        super().__init__()
        self.future_steps = future_steps
        self.fit_steps = fit_steps
        self.hold_lateral = hold_lateral

    def forward(self, hist: Tensor) -> Tensor:
        step = least_squares_step(hist, min(self.fit_steps, hist.shape[1]))  # (B, 2)
        if self.hold_lateral:
            step = torch.stack([torch.zeros_like(step[:, 0]), step[:, 1]], dim=-1)
        tau = torch.arange(1, self.future_steps + 1, device=hist.device, dtype=hist.dtype)  # (T_f,)
        pred = hist[:, -1:, :] + tau.view(1, -1, 1) * step.unsqueeze(1)  # (B, T_f, 2)
        return pred.unsqueeze(1)  # (B, 1, T_f, 2)


def residual_prior(kind: str, future_steps: int, fit_steps: int = 5) -> nn.Module:
    """The trajectory EPN's decoders add their output to: constant_velocity (last step),
    smoothed (least-squares velocity over fit_steps) or lane_keeping (smoothed, lateral held)."""
    if kind == "constant_velocity":
        return ConstantVelocity(future_steps)
    if kind in ("smoothed", "lane_keeping"):
        return SmoothedVelocity(future_steps, fit_steps, hold_lateral=kind == "lane_keeping")
    raise ValueError(f"unknown residual prior {kind!r}")
