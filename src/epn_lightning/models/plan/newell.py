"""Newell's car-following model on the ego's plan: the `newell` trajectory prior, the
`newell_following` rule, the reaction the plan gain reads under `net.plan_gain_signal=newell`
(`newell_reaction`), and who counts as the ego's follower."""

import torch
import torch.nn.functional as F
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


def newell_position(
    ego: Tensor, free: Tensor, ahead: Tensor, gate: float, delay_steps: int, spacing: float
) -> Tensor:
    """Newell's longitudinal position of a target (B, Tf) behind the ego's path: min(free(h),
    ego_y(h - delay) - spacing) where the ego is ahead of it at t (`ahead` (B,)), within `gate` of
    its lateral position at t at h - delay, and was ahead of it on its own path at the first step
    it was in that lane; free(h) elsewhere (a target that has passed the ego before the ego
    enters its lane is not held; one held stays held, it cannot pass within the lane).
    ego (B, Th + Tf, 2): the ego's history then its path, target-relative (the target at the
    origin at t); free (B, Tf): the target's own path, extended before t at its first step's
    speed; gate and spacing in the same units. Step h reads the ego's path up to h - delay only."""
    lagged, near = held_by_ego(ego, free, ahead, gate, delay_steps)
    return torch.minimum(free, torch.where(near, lagged[..., 1] - spacing, free))


def held_by_ego(
    ego: Tensor, free: Tensor, ahead: Tensor, gate: float, delay_steps: int
) -> tuple[Tensor, Tensor]:
    """The ego at h - delay (B, Tf, 2) and whether it holds the target back at step h (B, Tf)
    bool: the ego is ahead of it at t (`ahead` (B,)), within `gate` of its lateral position at t
    at h - delay, and was ahead of it on its own path at the first step it was in that lane.
    ego (B, Th + Tf, 2): its history then its path, target-relative; free (B, Tf): the target's
    own path (before t at its first step's speed). Shared by Newell's and Krauss's reactions."""
    total, future = ego.shape[1], free.shape[1]
    if not 0 <= delay_steps <= total - future:
        raise ValueError(f"a reaction delay of {delay_steps} steps needs at least that many history steps")
    lagged = ego[:, total - future - delay_steps : total - delay_steps]  # (B, Tf, 2): the ego at h - delay
    step = torch.arange(1 - delay_steps, future + 1 - delay_steps, device=free.device)  # (Tf,) h - delay
    before = step.clamp(max=0).to(free.dtype) * free[:, :1]  # (B, Tf): the target before t, at its speed
    own = torch.where(step >= 1, F.pad(free, (delay_steps, 0))[:, :future], before)  # (B, Tf) at h - delay
    in_lane = lagged[..., 0].abs() < gate  # (B, Tf)
    first = in_lane.int().argmax(dim=1, keepdim=True)  # (B, 1): the first lagged step in the lane
    entered_ahead = (lagged[..., 1] > own).gather(1, first)  # (B, 1): the ego ahead of the target there
    return lagged, ahead.unsqueeze(1) & in_lane & entered_ahead


def newell_reaction(
    path: Tensor,
    ego_cv: Tensor,
    ego_hist: Tensor,
    free: Tensor,
    gate: float,
    delay_steps: int,
    spacing: float,
) -> Tensor:
    """The longitudinal shift (B, Tf) Newell's model gives a target when the ego follows `path`
    instead of its constant-velocity extrapolation `ego_cv` (both (B, Tf, 2), target-relative,
    after its history ego_hist (B, Th, 2)): `newell_position` under the one minus under the
    other. 0 for a target the ego is not ahead of, and for one that stays free of the ego under
    both (a long gap); the ego's deviation delayed where it is held by the ego under both; a
    braking cut-in close ahead slows it. Reads each path up to h - delay."""
    ahead = ego_hist[:, -1, 1] > 0  # (B,)

    def position(future: Tensor) -> Tensor:
        ego = torch.cat([ego_hist, future], dim=1)  # (B, Th + Tf, 2)
        return newell_position(ego, free, ahead, gate, delay_steps, spacing)

    return position(path) - position(ego_cv)  # (B, Tf)
