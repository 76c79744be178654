"""Ego plans: what the model is told the ego will do (`epn-eval plan=...`, `epn-predict plans=[...]`).

Each rule starts from the ego's state at t: its position history (x_t the last point), its speed
v at t; tau = 1/rate .. T_f/rate seconds. Positions in metres in any frame whose +y is the
direction of travel and +x the right (the canonical frame, target-relative or not).

- recorded: the ego's ground-truth future (the paper's plan; needs the recorded future).
- constant_velocity: the ego's last history displacement extrapolated (extrapolation.py, as the
  constant-velocity baseline).
- brake: BRAKE_DECEL_MPS2 from v to standstill, along the recorded path (the polyline from x_t
  through the recorded future; where the path is shorter than the braking distance, the plan
  stops at its end); without a recorded future, straight along +y.
- accelerate: ACCEL_MPS2 from v, straight along +y: y_t + v tau + a tau^2 / 2, x = x_t.
- left / right: a lane change of `lane_width` (LANE_WIDTH_M) at constant speed: y_t + v tau,
  x_t -/+ lane_width * q(tau / LANE_CHANGE_S), q(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1] (the
  minimum-jerk profile: zero lateral speed and acceleration at both ends), 1 after.

A user's own plans come from a CSV with columns PLAN_CSV_COLUMNS (`plan, step, x_m, y_m`,
steps 1..T_f): `read_plans_csv` / `write_plans_csv`.
"""

from collections.abc import Mapping
from pathlib import Path
from typing import Final

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from epn_lightning.data.batch import TrajectoryBatch, WhatIfBatch
from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.rawio import FLOAT32_MAX
from epn_lightning.errors import InputFileError
from epn_lightning.extrapolation import constant_velocity

PLANS: Final[tuple[str, ...]] = ("recorded", "constant_velocity", "brake", "accelerate", "left", "right")
BRAKE_DECEL_MPS2: Final[float] = 3.0
ACCEL_MPS2: Final[float] = 1.5
LANE_CHANGE_S: Final[float] = 4.0
LANE_WIDTH_M: Final[float] = 3.6576
"""12 ft, the US Interstate lane (NGSIM); highD's lanes are about 3.75 m."""
PLAN_CSV_COLUMNS: Final[tuple[str, ...]] = ("plan", "step", "x_m", "y_m")


def check_plan(plan: str) -> str:
    if plan not in PLANS:
        raise ValueError(f"unknown plan {plan!r}; expected one of {PLANS}")
    return plan


def constant_velocity_plan(ego_hist: Tensor, future_steps: int) -> Tensor:
    """ego_hist (B, Th, 2) -> (B, Tf, 2): x_t + tau (x_t - x_{t-1}), tau = 1..Tf."""
    return constant_velocity(ego_hist, future_steps)


def braking_distance(speed: Tensor, future_steps: int, rate_hz: float, decel: float) -> Tensor:
    """Distance travelled (B, Tf) at steps 1..Tf braking at `decel` from speed (B,) to standstill."""
    tau = torch.arange(1, future_steps + 1, device=speed.device, dtype=speed.dtype) / rate_hz  # (Tf,)
    v = speed.clamp(min=0.0).unsqueeze(1)  # (B, 1)
    moving = v * tau - 0.5 * decel * tau.square()  # (B, Tf)
    stopped = v.square() / (2.0 * decel)  # (B, 1)
    return torch.where(tau < v / decel, moving, stopped)


def along_path(path: Tensor, distance: Tensor) -> Tensor:
    """Points (B, T, 2) at arc lengths distance (B, T) along polylines path (B, P, 2), clamped to its end."""
    segment = torch.linalg.vector_norm(path[:, 1:] - path[:, :-1], dim=-1)  # (B, P-1)
    arc = torch.cat([segment.new_zeros(segment.shape[0], 1), segment.cumsum(dim=1)], dim=1)  # (B, P)
    distance = torch.minimum(distance, arc[:, -1:])  # (B, T)
    index = (torch.searchsorted(arc.contiguous(), distance.contiguous(), right=True) - 1).clamp(
        0, segment.shape[1] - 1
    )  # (B, T)
    length = segment.gather(1, index)  # (B, T)
    start = arc.gather(1, index)  # (B, T)
    fraction = torch.where(length > 0, (distance - start) / length.clamp(min=1e-9), 0.0).clamp(0.0, 1.0)
    index2 = index.unsqueeze(-1).expand(-1, -1, 2)  # (B, T, 2)
    first, second = path.gather(1, index2), path.gather(1, index2 + 1)  # (B, T, 2)
    return first + fraction.unsqueeze(-1) * (second - first)


def braking_plan(
    ego_hist: Tensor, plan: Tensor, ego_speed: Tensor, rate_hz: float, decel: float = BRAKE_DECEL_MPS2
) -> Tensor:
    """(B, Tf, 2): the ego braking at `decel` from ego_speed (B,) along [ego_hist[:, -1], plan]."""
    path = torch.cat([ego_hist[:, -1:], plan], dim=1)  # (B, Tf+1, 2)
    return along_path(path, braking_distance(ego_speed, plan.shape[1], rate_hz, decel))


def future_times(future_steps: int, rate_hz: float, like: Tensor) -> Tensor:
    """tau (Tf,) in seconds: 1/rate .. Tf/rate, on like's device and dtype."""
    return torch.arange(1, future_steps + 1, device=like.device, dtype=like.dtype) / rate_hz


def lane_change_profile(u: Tensor) -> Tensor:
    """q(u) = 10u^3 - 15u^4 + 6u^5 for u clamped to [0, 1]: 0 -> 0, 1/2 -> 1/2, 1 -> 1."""
    u = u.clamp(0.0, 1.0)
    return u.pow(3) * (10.0 - 15.0 * u + 6.0 * u.square())


def along_road(position: Tensor, lateral: Tensor, longitudinal: Tensor) -> Tensor:
    """position (B, 2) + (lateral, longitudinal) offsets (B, Tf) each -> (B, Tf, 2)."""
    return position.unsqueeze(1) + torch.stack([lateral, longitudinal], dim=-1)


def accelerating_plan(
    position: Tensor, speed: Tensor, future_steps: int, rate_hz: float, accel: float = ACCEL_MPS2
) -> Tensor:
    """(B, Tf, 2): from position (B, 2) at speed (B,), accelerating at `accel` along +y."""
    tau = future_times(future_steps, rate_hz, position)  # (Tf,)
    distance = speed.unsqueeze(1) * tau + 0.5 * accel * tau.square()  # (B, Tf)
    return along_road(position, torch.zeros_like(distance), distance)


def lane_change_plan(
    position: Tensor,
    speed: Tensor,
    future_steps: int,
    rate_hz: float,
    direction: int,
    lane_width: float = LANE_WIDTH_M,
    duration: float = LANE_CHANGE_S,
) -> Tensor:
    """(B, Tf, 2): constant speed along +y, x moving by direction * lane_width (-1 left,
    +1 right) with the profile q(tau / duration)."""
    if direction not in (-1, 1):
        raise ValueError(f"direction must be -1 (left) or +1 (right), got {direction}")
    tau = future_times(future_steps, rate_hz, position)  # (Tf,)
    lateral = direction * lane_width * lane_change_profile(tau / duration)  # (Tf,)
    distance = speed.unsqueeze(1) * tau  # (B, Tf)
    return along_road(position, lateral.expand_as(distance), distance)


def make_plan(
    name: str,
    ego_hist: Tensor,
    ego_speed: Tensor,
    future_steps: int,
    rate_hz: float,
    recorded: Tensor | None = None,
    lane_width: float = LANE_WIDTH_M,
) -> Tensor:
    """The named rule (module docstring) from ego_hist (B, Th, 2), ego_speed (B,) and, where
    known, the recorded future (B, Tf, 2) -> (B, Tf, 2)."""
    check_plan(name)
    position = ego_hist[:, -1]  # (B, 2)
    if name == "recorded":
        if recorded is None:
            raise ValueError(
                "plan 'recorded' needs the ego's recorded future, which this scene does not have"
            )
        return recorded
    if name == "constant_velocity":
        return constant_velocity_plan(ego_hist, future_steps)
    if name == "brake":
        if recorded is not None:
            return braking_plan(ego_hist, recorded, ego_speed, rate_hz)
        distance = braking_distance(ego_speed, future_steps, rate_hz, BRAKE_DECEL_MPS2)  # (B, Tf)
        return along_road(position, torch.zeros_like(distance), distance)
    if name == "accelerate":
        return accelerating_plan(position, ego_speed, future_steps, rate_hz)
    return lane_change_plan(
        position, ego_speed, future_steps, rate_hz, -1 if name == "left" else 1, lane_width
    )


def apply_plan(batch: TrajectoryBatch, plan: str, rate_hz: float) -> TrajectoryBatch:
    """The batch showing the named plan, the recorded one kept beside it (a WhatIfBatch;
    `recorded` returns the batch itself)."""
    check_plan(plan)
    if plan == "recorded":
        return batch
    plain = batch.recorded() if isinstance(batch, WhatIfBatch) else batch
    shown = make_plan(plan, plain.ego_hist, plain.ego_speed, plain.plan.shape[1], rate_hz, plain.plan)
    return WhatIfBatch.showing(plain, shown)


class WithPlan:
    """A collate function that shows the model the named plan (`apply_plan`): the test loader's
    under `plan=...`. Picklable, so DataLoader workers and ddp_spawn can take it."""

    def __init__(self, plan: str, rate_hz: float) -> None:
        self.plan = check_plan(plan)
        self.rate_hz = float(rate_hz)

    def __call__(self, batch: TrajectoryBatch) -> TrajectoryBatch:
        return apply_plan(batch, self.plan, self.rate_hz)


def write_plans_csv(path: Path, plans: Mapping[str, np.ndarray | Tensor]) -> Path:
    """Write named plans (Tf, 2) each as PLAN_CSV_COLUMNS rows, steps 1..Tf; returns path."""
    frames = []
    for name, plan in plans.items():
        points = np.asarray(plan.detach().cpu() if isinstance(plan, Tensor) else plan, dtype=np.float64)
        steps = np.arange(1, points.shape[0] + 1)
        frames.append(pd.DataFrame({"plan": name, "step": steps, "x_m": points[:, 0], "y_m": points[:, 1]}))
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(PLAN_CSV_COLUMNS))
    path.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(path, index=False, float_format="%.6f")
    return path


def read_plans_csv(path: Path, future_steps: int) -> dict[str, np.ndarray]:
    """Named plans (Tf, 2) float64 from a CSV with PLAN_CSV_COLUMNS, in the order they appear.

    Every plan needs a non-empty name and each step 1..future_steps exactly once, with x_m, y_m
    finite in float32 (the dtype the models compute in); anything else is a DataFormatError
    naming the file, the line and the column (InputFileError for a missing file)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "a plans CSV file (plans_csv)", found="no such file")
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise DataFormatError(
            path, f"a plans CSV ({', '.join(PLAN_CSV_COLUMNS)})", line=1, found="an empty file"
        ) from None
    except UnicodeDecodeError as error:
        raise DataFormatError(path, "UTF-8 text", found=f"byte offset {error.start} is not UTF-8") from None
    except pd.errors.ParserError as error:
        raise DataFormatError(path, "a plans CSV", found=str(error).strip()) from None
    missing = [c for c in PLAN_CSV_COLUMNS if c not in table.columns]
    if missing:
        raise DataFormatError(
            path,
            f"a column named {missing[0]!r} in the header ({', '.join(PLAN_CSV_COLUMNS)})",
            line=1,
            column=missing[0],
            found="header " + ",".join(map(str, table.columns)),
        )
    if table.empty:
        raise DataFormatError(path, "plan rows after the header", line=2, found="no rows")
    names = table["plan"].astype(str).str.strip()
    empty = np.flatnonzero((names == "").to_numpy())
    if empty.size:
        raise DataFormatError(path, "a plan name", line=int(empty[0]) + 2, column="plan", found="")
    table["plan"] = names
    for column in ("step", "x_m", "y_m"):
        raw = table[column]
        values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
        bound = FLOAT32_MAX if column != "step" else np.inf
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(~(np.abs(values) <= bound))
        if bad.size:
            row = int(bad[0])
            expected = (
                "a step number"
                if column == "step"
                else f"a number finite in float32 (|x| <= {FLOAT32_MAX:.3g})"
            )
            raise DataFormatError(path, expected, line=row + 2, column=column, found=str(raw.iloc[row]))
        table[column] = values
    plans: dict[str, np.ndarray] = {}
    expected = np.arange(1, future_steps + 1)
    for name, group in table.groupby("plan", sort=False):
        steps = group["step"].to_numpy()
        if steps.shape[0] != future_steps or not np.array_equal(np.sort(steps), expected):
            wrong = np.flatnonzero(~np.isin(steps, expected) | pd.Series(steps).duplicated().to_numpy())
            line = int(group.index[wrong[0]]) + 2 if wrong.size else None
            have = sorted(set(float(s) for s in steps))
            shown = ", ".join(f"{s:g}" for s in have[:3]) + (f" .. {have[-1]:g}" if len(have) > 3 else "")
            raise DataFormatError(
                path,
                f"each step 1..{future_steps} exactly once in plan {name!r} (T_f = {future_steps})",
                line=line,
                column="step" if line is not None else None,
                found=f"{steps.shape[0]} rows, steps {shown}",
            )
        ordered = group.sort_values("step")
        plans[str(name)] = ordered[["x_m", "y_m"]].to_numpy(dtype=np.float64)  # (Tf, 2)
    return plans
