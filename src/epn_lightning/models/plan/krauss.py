"""Krauss's safe-speed car-following model on the ego's plan (`net.reaction_model=krauss`): the
reaction the plan gain reads (and `net.newell_reaction_fixed` adds) instead of Newell's.

A follower that the ego holds back (`newell.held_by_ego`, one step late) drives at the largest
speed that lets it stop behind the ego if the ego brakes at `decel` after its headway `tau`
(Krauss 1998; SUMO's default model):

    v_safe = v_l + (gap - v_l tau) / ((v_l + v) / (2 decel) + tau),   gap = y_l - y - spacing,

capped by its own free path's speed and by `accel`, and braking at most at `emergency`. The free
path is the target's own path, with `headroom` m/s more speed than it has (reached at `accel`):
a follower held back would go a little faster if the ego let it. Where
Newell's follower copies the ego's motion a delay later, this one closes or opens its gap
towards the headway its speed asks for, so a close, fast follower behind a braking ego falls
back further than the ego itself. Step h reads the ego's path up to h - 1.

With `net.krauss_tau_learnt` each target's headway is learnt from enc (`KraussHeadway`): drivers
keep different headways (a truck, a dawdling driver), and a follower's reaction to the ego it
follows can be fitted on recorded data without the ego's leader confounding it.
"""

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from epn_lightning.models.plan.gain import zero_started_mlp
from epn_lightning.models.plan.newell import held_by_ego

REACTION_LAG_STEPS: int = 1
"""Krauss's follower at step h reads the ego at step h - 1 (its position and speed)."""


HEADWAY_RANGE: float = 2.0
"""`KraussHeadway` keeps each headway within [tau_s / this, tau_s * this]."""


@dataclass(frozen=True)
class KraussParams:
    """Krauss's constants, in SI units, and the frame they are applied in: `step_s` the sample
    period, `metres_per_unit` the positions' unit (the network's position scale)."""

    tau_s: float  # the headway the follower keeps for its reaction (s)
    decel_mps2: float  # the braking it assumes of the ego and uses itself (m/s^2)
    accel_mps2: float  # its largest acceleration (m/s^2)
    emergency_mps2: float  # its largest braking (m/s^2)
    spacing_m: float  # centre-to-centre distance at standstill (m)
    headroom_mps: float  # the speed its free path gains over its own path, reached at accel_mps2 (m/s)
    step_s: float
    metres_per_unit: float


class KraussHeadway(nn.Module):
    """enc (B, E) -> each target's headway (B,) in s: `tau_s` times a factor within
    [1 / HEADWAY_RANGE, HEADWAY_RANGE] from a small MLP of enc. The last layer starts at zero, so
    an untrained headway is `tau_s` for every target."""

    def __init__(self, enc_size: int, hidden: int, slope: float, tau_s: float) -> None:
        super().__init__()
        self.tau_s = tau_s
        self.mlp = zero_started_mlp(enc_size, hidden, 1, slope)

    def forward(self, enc: Tensor) -> Tensor:
        log_factor = math.log(HEADWAY_RANGE) * torch.tanh(self.mlp(enc)[:, 0])  # (B,)
        return self.tau_s * torch.exp(log_factor)  # (B,) s


def free_headroom(future: int, params: KraussParams) -> Tensor:
    """The distance (Tf,) in metres that `headroom_mps` adds to a free path by each step: its extra
    speed rises at `accel_mps2` from t and stays at `headroom_mps`."""
    elapsed = torch.arange(1, future + 1, dtype=torch.float32) * params.step_s  # (Tf,) s after t
    extra_speed = (elapsed * params.accel_mps2).clamp(max=params.headroom_mps)  # (Tf,) m/s
    return torch.cumsum(extra_speed * params.step_s, dim=0)  # (Tf,) m


def krauss_position(
    ego: Tensor, free: Tensor, ahead: Tensor, gate: float, params: KraussParams, tau_s: Tensor | None = None
) -> Tensor:
    """The target's longitudinal position (B, Tf) as Krauss's follower behind the ego's path,
    where the ego holds it back (`held_by_ego` one step late), else its own free path.
    ego (B, Th + Tf, 2): the ego's history then its path, target-relative (the target at the
    origin at t); free (B, Tf): the target's own path; `ahead` (B,) the ego ahead at t; gate and
    positions in the same units; `tau_s` (B,) each target's headway in s, else `params.tau_s`.
    Needs Th >= 2 (the ego's speed at t)."""
    total, future = ego.shape[1], free.shape[1]
    if total - future < 2:
        raise ValueError("Krauss's reaction needs at least 2 history steps (the ego's speed at t)")
    dt, unit = params.step_s, params.metres_per_unit
    tau = params.tau_s if tau_s is None else tau_s  # s, a float or (B,)
    if params.headroom_mps > 0:  # a plain float: the default 0 adds nothing to the hot path
        free = free + free_headroom(future, params).to(free) / unit  # (B, Tf)
    _, near = held_by_ego(ego, free, ahead, gate, REACTION_LAG_STEPS)  # (B, Tf)
    ego_y = ego[..., 1] * unit  # (B, Th + Tf) metres
    lead_y = ego_y[:, total - future - 1 : total - 1]  # (B, Tf): the ego at h - 1
    lead_v = ((lead_y - ego_y[:, total - future - 2 : total - 2]) / dt).clamp(min=0)  # (B, Tf)
    free_m = free * unit  # (B, Tf)
    free_v = (free_m - F.pad(free_m, (1, 0))[:, :future]) / dt  # (B, Tf): its own speed at each step
    y = torch.zeros_like(free_m[:, 0])  # (B,)
    v = free_v[:, 0]  # (B,) its speed at t
    positions = []
    for h in range(future):
        gap = lead_y[:, h] - y - params.spacing_m
        safe = lead_v[:, h] + (gap - lead_v[:, h] * tau) / (
            (lead_v[:, h] + v) / (2 * params.decel_mps2) + tau
        )
        wanted = torch.minimum(free_v[:, h], v + params.accel_mps2 * dt)
        braked = torch.maximum(torch.minimum(wanted, safe), (v - params.emergency_mps2 * dt).clamp(min=0))
        v = torch.where(near[:, h], braked, wanted)
        y = y + v * dt
        positions.append(y)
    return torch.stack(positions, dim=1) / unit  # (B, Tf)


def krauss_reaction(
    path: Tensor,
    ego_cv: Tensor,
    ego_hist: Tensor,
    free: Tensor,
    gate: float,
    params: KraussParams,
    tau_s: Tensor | None = None,
) -> Tensor:
    """The longitudinal shift (B, Tf) Krauss's model gives a target when the ego follows `path`
    instead of its constant-velocity extrapolation `ego_cv` (both (B, Tf, 2), target-relative,
    after ego_hist (B, Th, 2)): `krauss_position` under the one minus under the other, with each
    target's headway `tau_s` (B,) if given. 0 for a target the ego is not ahead of and for one
    free of it under both. Reads each path up to h - 1."""
    batch = path.shape[0]
    ahead = ego_hist[:, -1, 1] > 0  # (B,)
    history = ego_hist.repeat(2, 1, 1)  # (2B, Th, 2): both paths in one loop
    ego = torch.cat([history, torch.cat([path, ego_cv], dim=0)], dim=1)  # (2B, Th + Tf, 2)
    tau = None if tau_s is None else tau_s.repeat(2)  # (2B,)
    positions = krauss_position(ego, free.repeat(2, 1), ahead.repeat(2), gate, params, tau)  # (2B, Tf)
    return positions[:batch] - positions[batch:]  # (B, Tf)
