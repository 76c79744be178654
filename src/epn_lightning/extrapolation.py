"""Constant-velocity extrapolation of a track: the one formula behind the constant-velocity
baseline, the residual prior and the constant-velocity ego plan."""

import torch
from torch import Tensor


def constant_velocity(hist: Tensor, future_steps: int) -> Tensor:
    """y_tau = x_t + tau * (x_t - x_{t-1}), tau = 1..T_f: hist (B, T_h, 2) -> (B, T_f, 2)."""
    step = hist[:, -1] - hist[:, -2]  # (B, 2) displacement per sample interval
    tau = torch.arange(1, future_steps + 1, device=hist.device, dtype=hist.dtype)  # (T_f,)
    return hist[:, -1:, :] + tau.view(1, -1, 1) * step.unsqueeze(1)  # (B, T_f, 2)
