"""Newell's car-following model on the ego's plan: the `newell` trajectory prior and the
`newell_following` rule, and who counts as the ego's follower."""

import torch
from torch import Tensor, nn

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.relations import FOLLOWER


def newell_delay_steps(delay_s: float, rate_hz: float) -> int:
    """Newell's delay (`net.newell_delay_s`) in whole steps at `rate_hz`."""
    return round(delay_s * rate_hz)


def checked_gate(gate_lateral: float | None) -> float | None:
    """A follower gate for `behind_ego`: None (no gate) or > 0; ValueError otherwise."""
    if gate_lateral is not None and not gate_lateral > 0:
        raise ValueError(f"the follower's lateral gate must be > 0, got {gate_lateral}")
    return gate_lateral


def behind_ego(batch: TrajectoryBatch, gate_lateral: float | None) -> Tensor:
    """(B,) bool: the target is a follower (the ego directly ahead in its lane) and, with a gate,
    less than `gate_lateral` (the batch's units) beside the ego at t. One further aside shares
    the ego's lane id but is passing or leaving it, not following (`net.follower_gate_lateral_m`)."""
    behind = batch.relation == FOLLOWER  # (B,)
    if gate_lateral is None:
        return behind
    return behind & ((batch.ego_hist[:, -1, 0] - batch.hist[:, -1, 0]).abs() < gate_lateral)


class NewellPrior(nn.Module):
    """`net.residual_prior=newell`: the `lane_keeping` rule it is given, except that a
    follower (relation FOLLOWER: the ego directly ahead in its lane) repeats the ego's planned
    longitudinal motion `delay_steps` later, as in Newell's simplified car-following model
    (Newell 2002): y(t + h) = y(t) + y_ego(t + h - delay) - y_ego(t - delay), the ego's positions
    up to t from its history and after t from the plan. A follower whose lateral offset from the
    ego at t is `gate_lateral` or more (in the batch's units; None = no gate) is not behind the ego
    but beside it, passing or leaving, and keeps lane keeping. Linear in positions, so it works in
    any units. It reads the plan, so it is recomputed under every plan.
    (batch, plan (B, T_f, 2) or None for batch.plan) -> (B, 1, T_f, 2)."""

    reads_plan = True

    def __init__(
        self,
        lane_keeping: nn.Module,
        delay_steps: int,
        gate_lateral: float | None = None,
    ) -> None:
        super().__init__()
        if delay_steps < 0:
            raise ValueError(f"the Newell delay must be >= 0 steps, got {delay_steps}")
        self.lane_keeping = lane_keeping  # hist (B, T_h, 2) -> (B, 1, T_f, 2)
        self.delay = delay_steps
        self.gate_lateral = checked_gate(gate_lateral)

    def forward(self, batch: TrajectoryBatch, plan: Tensor | None = None) -> Tensor:
        plan = batch.plan if plan is None else plan  # (B, T_f, 2)
        keep = self.lane_keeping(batch.hist)  # (B, 1, T_f, 2)
        th, tf = batch.ego_hist.shape[1], plan.shape[1]
        if self.delay >= th:
            raise ValueError(f"a Newell delay of {self.delay} steps needs more than {th} history steps")
        ego_y = torch.cat([batch.ego_hist[..., 1], plan[..., 1]], dim=1)  # (B, T_h + T_f) at t-T_h+1 .. t+T_f
        now = th - 1 - self.delay  # index of the ego at t - delay
        follow = (
            batch.hist[:, -1:, 1] + ego_y[:, now + 1 : now + 1 + tf] - ego_y[:, now : now + 1]
        )  # (B, T_f)
        behind = behind_ego(batch, self.gate_lateral)  # (B,)
        y = torch.where(behind.view(-1, 1), follow, keep[:, 0, :, 1])  # (B, T_f)
        return torch.stack([keep[:, 0, :, 0], y], dim=-1).unsqueeze(1)  # (B, 1, T_f, 2)
