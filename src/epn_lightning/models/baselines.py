"""Baselines without learning: constant velocity, lane keeping, plan following (IDM); also the
trajectories EPN's decoders add their output to (`net.cv_residual`, `net.residual_prior`)."""

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor, nn

from epn_lightning.conf_path import yaml_defaults
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.relations import FOLLOWER
from epn_lightning.extrapolation import constant_velocity

_BASELINE = yaml_defaults("model/plan_following.yaml", "baseline")
"""The rules' defaults: conf/model/plan_following.yaml `baseline` (the one place they are written)."""
_IDM = _BASELINE["idm"]


class ConstantVelocity(nn.Module):
    """Extrapolate the last history displacement: y_tau = x_t + tau * (x_t - x_{t-1}), tau = 1..T_f.

    No parameters; hist (B, T_h, 2) -> (B, 1, T_f, 2) (one mode).
    """

    def __init__(self, future_steps: int = 25):
        super().__init__()
        self.future_steps = future_steps

    def forward(self, hist: Tensor) -> Tensor:
        return constant_velocity(hist, self.future_steps).unsqueeze(1)  # (B, 1, T_f, 2)


@dataclass(frozen=True)
class IDMConfig:
    """Intelligent Driver Model (Treiber et al. 2000) of `plan_following`; textbook motorway values."""

    max_accel_mps2: float = _IDM["max_accel_mps2"]  # a
    comfortable_decel_mps2: float = _IDM["comfortable_decel_mps2"]  # b
    min_gap_m: float = _IDM["min_gap_m"]  # s0, bumper to bumper at standstill
    time_headway_s: float = _IDM["time_headway_s"]  # T
    exponent: float = _IDM["exponent"]  # delta
    vehicle_length_m: float = _IDM[
        "vehicle_length_m"
    ]  # the ego's length: gap = distance between centres - this
    min_desired_speed_mps: float = _IDM[
        "min_desired_speed_mps"
    ]  # desired speed v0 = the follower's current speed, at least this


@dataclass(frozen=True)
class BaselineConfig:
    """Settings of the no-learning baselines `lane_keeping` and `plan_following`."""

    fit_window_s: float = _BASELINE[
        "fit_window_s"
    ]  # longitudinal velocity: least-squares slope over this much history
    idm: IDMConfig = field(default_factory=IDMConfig)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> "BaselineConfig":
        values = dict(values or {})
        idm = IDMConfig(**dict(values.pop("idm", None) or {}))
        return cls(idm=idm, **values)


def least_squares_step(hist: Tensor, points: int) -> Tensor:
    """Displacement per step (B, 2): least-squares slope of the last `points` positions of hist (B, Th, 2)."""
    window = hist[:, -points:]  # (B, n, 2)
    n = window.shape[1]
    if n < 2:
        raise ValueError(f"a least-squares velocity needs at least 2 positions, got {n}")
    tau = torch.arange(n, device=hist.device, dtype=hist.dtype) - (n - 1) / 2  # (n,) centred times
    centred = window - window.mean(dim=1, keepdim=True)  # (B, n, 2)
    return (tau.view(1, -1, 1) * centred).sum(dim=1) / tau.square().sum()  # (B, 2)


class LaneKeeping(nn.Module):
    """Lateral position held at x_t; longitudinal y_t + tau * v_y, v_y the least-squares slope of
    the last `fit_points` history positions. batch (metres) -> (B, 1, T_f, 2)."""

    def __init__(self, future_steps: int, fit_points: int) -> None:
        super().__init__()
        self.future_steps = future_steps
        self.fit_points = fit_points

    def forward(self, batch: TrajectoryBatch) -> Tensor:
        hist = batch.hist  # (B, Th, 2)
        step_y = least_squares_step(hist, self.fit_points)[:, 1]  # (B,)
        tau = torch.arange(1, self.future_steps + 1, device=hist.device, dtype=hist.dtype)  # (T_f,)
        y = hist[:, -1:, 1] + tau.view(1, -1) * step_y.unsqueeze(1)  # (B, T_f)
        x = hist[:, -1:, 0].expand_as(y)  # (B, T_f)
        return torch.stack([x, y], dim=-1).unsqueeze(1)  # (B, 1, T_f, 2)


def idm_acceleration(speed: Tensor, lead_speed: Tensor, gap: Tensor, p: IDMConfig, desired: Tensor) -> Tensor:
    """IDM: a [1 - (v / v0)^delta - (s* / s)^2], s* = s0 + max(0, v T + v dv / (2 sqrt(a b))),
    dv = v - v_lead; every tensor (B,)."""
    closing = speed - lead_speed  # (B,)
    wanted = p.min_gap_m + torch.clamp(
        speed * p.time_headway_s
        + speed * closing / (2.0 * (p.max_accel_mps2 * p.comfortable_decel_mps2) ** 0.5),
        min=0.0,
    )  # (B,)
    free = (speed / desired) ** p.exponent  # (B,)
    return p.max_accel_mps2 * (1.0 - free - (wanted / gap) ** 2)


def idm_rollout(
    start_y: Tensor, speed: Tensor, lead_start_y: Tensor, lead_y: Tensor, dt: float, p: IDMConfig
) -> Tensor:
    """Longitudinal positions (B, T) of a car following a leader whose positions lead_y (B, T)
    are given (lead_start_y (B,) at t). Each step: the leader's speed over the step, IDM
    acceleration from the gap at its start, v' = max(v + a dt, 0), y' = y + (v + v') dt / 2."""
    desired = speed.clamp(min=p.min_desired_speed_mps)  # (B,) keep the current speed when free
    y, v, lead_prev = start_y, speed, lead_start_y
    out = []
    for step in range(lead_y.shape[1]):
        lead = lead_y[:, step]  # (B,)
        gap = (lead_prev - y - p.vehicle_length_m).clamp(min=0.1)  # (B,)
        accel = idm_acceleration(v, (lead - lead_prev) / dt, gap, p, desired)
        v_next = (v + accel * dt).clamp(min=0.0)
        y = y + 0.5 * (v + v_next) * dt
        v, lead_prev = v_next, lead
        out.append(y)
    return torch.stack(out, dim=1)  # (B, T)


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


class PlanFollowing(nn.Module):
    """A follower (the ego directly ahead in its lane, less than `gate_lateral` m beside it;
    `behind_ego`) follows the ego's plan by IDM from its least-squares speed, lateral position
    held; every other target is lane keeping. batch (metres) -> (B, 1, T_f, 2)."""

    def __init__(
        self,
        future_steps: int,
        fit_points: int,
        rate_hz: float,
        idm: IDMConfig,
        gate_lateral: float | None = None,
    ) -> None:
        super().__init__()
        self.lane_keeping = LaneKeeping(future_steps, fit_points)
        self.fit_points = fit_points
        self.dt = 1.0 / rate_hz
        self.idm = idm
        self.gate_lateral = checked_gate(gate_lateral)

    def forward(self, batch: TrajectoryBatch) -> Tensor:
        pred = self.lane_keeping(batch)  # (B, 1, T_f, 2)
        speed = (least_squares_step(batch.hist, self.fit_points)[:, 1] / self.dt).clamp(min=0.0)  # (B,)
        follow = idm_rollout(
            batch.hist[:, -1, 1], speed, batch.ego_hist[:, -1, 1], batch.plan[:, :, 1], self.dt, self.idm
        )  # (B, T_f)
        follower = behind_ego(batch, self.gate_lateral).view(-1, 1)  # (B, 1)
        y = torch.where(follower, follow, pred[:, 0, :, 1])  # (B, T_f)
        return torch.stack([pred[:, 0, :, 0], y], dim=-1).unsqueeze(1)  # (B, 1, T_f, 2)


class ConstantVelocityHead(nn.Module):
    """ConstantVelocity on a batch's history: batch -> (B, 1, T_f, 2)."""

    def __init__(self, future_steps: int) -> None:
        super().__init__()
        self.cv = ConstantVelocity(future_steps)

    def forward(self, batch: TrajectoryBatch) -> Tensor:
        return self.cv(batch.hist)


BASELINE_HEADS: tuple[str, ...] = ("constant_velocity", "lane_keeping", "plan_following", "newell_following")


def newell_delay_steps(delay_s: float, rate_hz: float) -> int:
    """Newell's delay (`net.newell_delay_s`) in whole steps at `rate_hz`."""
    return round(delay_s * rate_hz)


def build_baseline(
    head: str,
    future_steps: int,
    rate_hz: float,
    config: BaselineConfig,
    newell_delay_s: float = 1.0,
    follower_gate_lateral_m: float | None = None,
) -> nn.Module:
    """The baseline of a no-learning variant's head; it maps a batch in metres to (B, 1, T_f, 2).
    `newell_delay_s` (net.*, shared with the newell prior) sets newell_following's delay,
    `follower_gate_lateral_m` the lateral gate of both car-following rules (`behind_ego`)."""
    fit_points = round(config.fit_window_s * rate_hz) + 1
    if head == "constant_velocity":
        return ConstantVelocityHead(future_steps)
    if head == "lane_keeping":
        return LaneKeeping(future_steps, fit_points)
    if head == "plan_following":
        return PlanFollowing(future_steps, fit_points, rate_hz, config.idm, follower_gate_lateral_m)
    if head == "newell_following":
        return NewellPrior(
            future_steps,
            fit_points,
            newell_delay_steps(newell_delay_s, rate_hz),
            gate_lateral=follower_gate_lateral_m,
        )
    raise ValueError(f"unknown baseline head {head!r}; expected one of {BASELINE_HEADS}")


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


class NewellPrior(nn.Module):
    """`net.residual_prior=newell`: lane keeping (`SmoothedVelocity`, lateral held), except that a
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
        future_steps: int,
        fit_steps: int,
        delay_steps: int,
        lateral_decay_steps: float = 0.0,
        gate_lateral: float | None = None,
    ) -> None:
        super().__init__()
        if delay_steps < 0:
            raise ValueError(f"the Newell delay must be >= 0 steps, got {delay_steps}")
        self.lane_keeping = SmoothedVelocity(future_steps, fit_steps, lateral_decay_steps)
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
        return NewellPrior(
            future_steps, fit_steps, newell_delay_steps, lateral_decay_steps, follower_gate_lateral
        )
    raise ValueError(f"unknown residual prior {kind!r}")
