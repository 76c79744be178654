"""Baselines without learning."""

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
