"""Baselines without learning: constant velocity, lane keeping, plan following (IDM), Newell
following; the trajectory priors they share with EPN are in models/priors.py."""

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor, nn

from epn_lightning.conf_path import yaml_defaults
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.models.plan.newell import NewellPrior, behind_ego, checked_gate, newell_delay_steps
from epn_lightning.models.priors import ConstantVelocity, SmoothedVelocity, least_squares_step

_BASELINE = yaml_defaults("model/_base.yaml", "baseline")
"""The rules' defaults: conf/model/_base.yaml `baseline` (the one place they are written)."""
_IDM = _BASELINE["idm"]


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
        lane_keeping = SmoothedVelocity(future_steps, fit_points, 0.0)
        return NewellPrior(lane_keeping, newell_delay_steps(newell_delay_s, rate_hz), follower_gate_lateral_m)
    raise ValueError(f"unknown baseline head {head!r}; expected one of {BASELINE_HEADS}")
