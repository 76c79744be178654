"""Fixtures shared by the tests and the benchmarks: synthetic batches and recordings.

- `synthetic_batch`: a TrajectoryBatch of realistic size and plausible highway motion (targets
  and neighbours moving along +y at 5-30 m/s, neighbours in distinct grid cells, the ego one of
  them), for model tests and throughput benchmarks;
- `synthetic_recording`: SYNTHETIC straight-lane traffic with random lane changes, a canonical
  Recording for preprocessing tests and speed checks;
- `scene_recording`: a hand-made scene of vehicles at constant speed, for exact sample tests.
"""

from typing import Any

import numpy as np
import pandas as pd
import torch

from epn_lightning import units
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.config import GridConfig
from epn_lightning.data.schema import Recording, canonical_tracks

LANE_WIDTH_M = 3.7


def _cars_recording(name: str, frame_rate: float, columns: dict[str, Any], source: str) -> Recording:
    """A Recording of `columns` (vehicle_id, frame, x, y, speed, accel, lane: arrays of one row
    per vehicle and frame, or scalars), every vehicle a car (vclass 2) of 4.5 m x 1.8 m."""
    table = pd.DataFrame({**columns, "vclass": 2, "length": 4.5, "width": 1.8})
    return Recording(name=name, frame_rate=frame_rate, tracks=canonical_tracks(table), source=source)


def synthetic_recording(
    num_vehicles: int = 2000,
    duration_s: float = 900.0,
    frame_rate: float = 10.0,
    lanes: int = 6,
    road_length_m: float = 600.0,
    seed: int = 0,
    name: str = "synthetic",
) -> Recording:
    """SYNTHETIC traffic: vehicles enter at y = 0 at random times and drive `road_length_m` at a
    constant random speed; about a third change lane once (x interpolated over 3 s)."""
    rng = np.random.default_rng(seed)
    total_frames = int(duration_s * frame_rate)
    speed = rng.uniform(9.0, 15.0, num_vehicles)
    length = np.minimum((road_length_m / speed * frame_rate).astype(np.int64), total_frames)
    entry = rng.integers(0, total_frames - length + 1)
    lane0 = rng.integers(1, lanes + 1, num_vehicles)
    change = rng.random(num_vehicles) < 0.33
    direction = np.where(lane0 == 1, 1, np.where(lane0 == lanes, -1, rng.choice([-1, 1], num_vehicles)))
    lane1 = np.where(change, lane0 + direction, lane0)
    switch = rng.integers(0, np.maximum(length, 1))
    vid = np.repeat(np.arange(1, num_vehicles + 1), length)
    k = np.arange(int(length.sum())) - np.repeat(np.cumsum(length) - length, length)
    v = np.repeat(speed, length)
    t = k / frame_rate
    ramp = np.clip((k - np.repeat(switch, length)) / (3.0 * frame_rate) + 0.5, 0.0, 1.0)
    x0 = (np.repeat(lane0, length) - 0.5) * LANE_WIDTH_M
    x1 = (np.repeat(lane1, length) - 0.5) * LANE_WIDTH_M
    lane = np.where(ramp >= 0.5, np.repeat(lane1, length), np.repeat(lane0, length))
    columns = {
        "vehicle_id": vid,
        "frame": np.repeat(entry, length) + k + 1,
        "x": x0 + (x1 - x0) * ramp + rng.normal(0.0, 0.05, k.shape[0]),
        "y": v * t,
        "speed": v,
        "accel": np.zeros(k.shape[0]),
        "lane": lane,
    }
    return _cars_recording(name, frame_rate, columns, "synthetic")


def scene_recording(
    vehicles: list[tuple[int, int, float, float]],
    first_frame: int = 1,
    last_frame: int = 100,
    speed: float = 10.0,
    frame_rate: float = 10.0,
    name: str = "scene",
) -> Recording:
    """A hand-made scene: (vehicle_id, lane, x, y at first_frame) per vehicle, all present at
    frames first_frame..last_frame and driving at the same constant `speed` along +y."""
    frames = np.arange(first_frame, last_frame + 1)
    n, f = len(vehicles), frames.shape[0]
    ids, lanes, xs, ys = (np.array(c) for c in zip(*vehicles, strict=True))
    t = np.tile((frames - first_frame) / frame_rate, n)
    columns = {
        "vehicle_id": np.repeat(ids, f),
        "frame": np.tile(frames, n),
        "x": np.repeat(xs.astype(float), f),
        "y": np.repeat(ys.astype(float), f) + speed * t,
        "speed": speed,
        "accel": 0.0,
        "lane": np.repeat(lanes, f),
    }
    return _cars_recording(name, frame_rate, columns, "scene")


def _steps(first: int, last: int, dt: float) -> torch.Tensor:
    return torch.arange(first, last + 1, dtype=torch.float32) * dt  # (T,)


def synthetic_batch(
    batch_size: int = 64,
    neighbours_per_sample: int = 15,
    history_steps: int = 15,
    future_steps: int = 25,
    grid: GridConfig | None = None,
    sample_rate_hz: float = units.SAMPLE_RATE_HZ,
    seed: int = 0,
) -> TrajectoryBatch:
    """A random but physically plausible batch; neighbour 0 of every sample is its ego, and its
    ego_hist that history with the dataset's padding (steps before the first observation repeat it)."""
    grid = grid or GridConfig()
    cells = grid.num_cells
    n_nbr = min(neighbours_per_sample, cells - 1)
    if n_nbr < 1:
        raise ValueError("need at least one neighbour (the ego) per sample")
    gen = torch.Generator().manual_seed(seed)
    b, dt = batch_size, 1.0 / sample_rate_hz
    t_hist = _steps(1 - history_steps, 0, dt)  # (Th,)
    t_fut = _steps(1, future_steps, dt)  # (Tf,)

    def motion(count: int) -> tuple[torch.Tensor, torch.Tensor]:
        vel = torch.stack(
            [0.3 * torch.randn(count, generator=gen), 5.0 + 25.0 * torch.rand(count, generator=gen)], dim=-1
        )  # (M, 2)
        acc = torch.stack([0.05 * torch.randn(count, generator=gen), torch.randn(count, generator=gen)], -1)
        return vel, acc

    def path(vel: torch.Tensor, acc: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return (
            vel.unsqueeze(1) * t.view(1, -1, 1) + 0.5 * acc.unsqueeze(1) * t.view(1, -1, 1) ** 2
        )  # (M, T, 2)

    def speed_accel(
        vel: torch.Tensor, acc: torch.Tensor, t: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        v = vel.unsqueeze(1) + acc.unsqueeze(1) * t.view(1, -1, 1)  # (M, T, 2)
        return v.norm(dim=-1), acc[:, 1:2].expand(-1, t.numel()).contiguous()  # (M, T) each

    vel, acc = motion(b)
    hist_speed, hist_accel = speed_accel(vel, acc, t_hist)

    score = torch.rand(b, cells, generator=gen)  # (B, H*W)
    score[:, grid.centre_cell] = -1.0  # the target's own cell stays empty
    nbr_cell = score.argsort(dim=1, descending=True)[:, :n_nbr].reshape(-1)  # (N,)
    nbr_sample = torch.arange(b).repeat_interleave(n_nbr)  # (N,)
    rows, cols = nbr_cell // grid.cols, nbr_cell % grid.cols
    offset = torch.stack(
        [(cols - grid.cols // 2) * grid.cell_width_m, (rows - grid.rows // 2) * grid.cell_length_m], dim=-1
    ).float()  # (N, 2) position at t relative to the target
    n_vel, n_acc = motion(nbr_cell.numel())
    nbr_hist = offset.unsqueeze(1) + path(n_vel, n_acc, t_hist) - path(vel, acc, t_hist)[nbr_sample]
    nbr_speed, nbr_accel = speed_accel(n_vel, n_acc, t_hist)
    first_seen = torch.randint(0, history_steps, (nbr_cell.numel(),), generator=gen)
    first_seen = torch.where(torch.rand(nbr_cell.numel(), generator=gen) < 0.8, 0, first_seen)  # (N,)
    nbr_valid = torch.arange(history_steps).unsqueeze(0) >= first_seen.unsqueeze(1)  # (N, Th)
    ego = torch.arange(b) * n_nbr  # (B,) neighbour 0 of every sample
    # As the dataset's: steps before the ego's first observation repeat its first observed position.
    ego_steps = torch.maximum(torch.arange(history_steps), first_seen[ego].unsqueeze(1))  # (B, Th)
    ego_hist = nbr_hist[ego].gather(1, ego_steps.unsqueeze(-1).expand(-1, -1, 2))  # (B, Th, 2)
    invalid = (~nbr_valid).unsqueeze(-1)
    nbr_hist = nbr_hist.masked_fill(invalid, 0.0)
    nbr_speed = nbr_speed.masked_fill(~nbr_valid, 0.0)
    nbr_accel = nbr_accel.masked_fill(~nbr_valid, 0.0)

    plan = (
        offset[ego].unsqueeze(1) + path(n_vel[ego], n_acc[ego], t_fut) - path(vel, acc, t_fut)
    )  # (B, Tf, 2)
    return TrajectoryBatch(
        hist=path(vel, acc, t_hist),
        hist_speed=hist_speed,
        hist_accel=hist_accel,
        fut=path(vel, acc, t_fut),
        nbr_hist=nbr_hist,
        nbr_speed=nbr_speed,
        nbr_accel=nbr_accel,
        nbr_valid=nbr_valid,
        nbr_sample=nbr_sample,
        nbr_cell=nbr_cell,
        plan=plan,
        ego_cell=nbr_cell[ego].clone(),
        lat_label=torch.randint(0, 3, (b,), generator=gen),
        lon_label=torch.randint(0, 2, (b,), generator=gen),
        recording=torch.zeros(b, dtype=torch.int64),
        target_id=torch.arange(b, dtype=torch.int64),
        ego_id=torch.arange(b, dtype=torch.int64) + 1000,
        frame=torch.full((b,), 100, dtype=torch.int64),
        relation=torch.randint(0, 4, (b,), generator=gen),
        ego_hist=ego_hist,
        ego_speed=nbr_speed[ego, -1].clone(),
    )


def losses_with_one_draw(
    base: torch.nn.Module, changed: torch.nn.Module, batch: TrajectoryBatch, seed: int
) -> tuple[tuple[torch.Tensor, dict[str, torch.Tensor]], tuple[torch.Tensor, dict[str, torch.Tensor]]]:
    """`changed` takes `base`'s weights, then both modules' `compute_loss(batch)` from the same
    torch seed (the same posterior draw): ((loss, parts) of base, (loss, parts) of changed)."""
    changed.load_state_dict(base.state_dict())
    torch.manual_seed(seed)
    of_base = base.compute_loss(batch)
    torch.manual_seed(seed)
    return of_base, changed.compute_loss(batch)
