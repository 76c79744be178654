"""A synthetic canonical recording (straight lanes, random lane changes) for speed checks."""

import numpy as np
import pandas as pd

from epn_lightning.data.schema import Recording, canonical_tracks

LANE_WIDTH_M = 3.7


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
    table = pd.DataFrame(
        {
            "vehicle_id": vid,
            "frame": np.repeat(entry, length) + k + 1,
            "x": x0 + (x1 - x0) * ramp + rng.normal(0.0, 0.05, k.shape[0]),
            "y": v * t,
            "speed": v,
            "accel": np.zeros(k.shape[0]),
            "lane": lane,
            "vclass": 2,
            "length": 4.5,
            "width": 1.8,
        }
    )
    return Recording(name=name, frame_rate=frame_rate, tracks=canonical_tracks(table), source="synthetic")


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
    table = pd.DataFrame(
        {
            "vehicle_id": np.repeat(ids, f),
            "frame": np.tile(frames, n),
            "x": np.repeat(xs.astype(float), f),
            "y": np.repeat(ys.astype(float), f) + speed * t,
            "speed": speed,
            "accel": 0.0,
            "lane": np.repeat(lanes, f),
            "vclass": 2,
            "length": 4.5,
            "width": 1.8,
        }
    )
    return Recording(name=name, frame_rate=frame_rate, tracks=canonical_tracks(table), source="scene")
