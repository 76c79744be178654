"""The canonical per-recording track table every reader produces.

Frame: per recording and driving direction, `x` is lateral (metres, increasing to the right of
the direction of travel), `y` is longitudinal (metres, increasing in the direction of travel).
Positions are box centres. Units: metres, seconds, m/s, m/s².
"""

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

TRACK_COLUMNS: dict[str, str] = {
    "vehicle_id": "int64",  # unique within the recording
    "frame": "int64",  # raw frame number at the recording's frame rate
    "x": "float64",  # lateral position of the box centre (m), + to the right
    "y": "float64",  # longitudinal position of the box centre (m), + along travel
    "speed": "float64",  # m/s, >= 0
    "accel": "float64",  # m/s², along travel
    "lane": "int64",  # 1 = leftmost lane in the direction of travel
    "vclass": "int64",  # 1 motorcycle, 2 car, 3 truck
    "length": "float64",  # m
    "width": "float64",  # m
}
"""Column name -> dtype of a canonical track table; rows sorted by (vehicle_id, frame)."""

VEHICLE_CLASSES: dict[str, int] = {"motorcycle": 1, "car": 2, "truck": 3}


@dataclass(frozen=True)
class Recording:
    """One recording (one driving direction of highD, one file/location-period of NGSIM)."""

    name: str  # unique, e.g. "01_upper" or "trajectories-0750am-0805am"
    frame_rate: float  # Hz of `tracks.frame`
    tracks: pd.DataFrame  # TRACK_COLUMNS, sorted by (vehicle_id, frame)
    source: str = ""  # path(s) it was read from, for messages
    checks: dict[str, int] = field(default_factory=dict)  # plausibility counts (data/plausibility.py)

    @property
    def num_vehicles(self) -> int:
        return int(self.tracks["vehicle_id"].nunique())


def canonical_tracks(frame: pd.DataFrame) -> pd.DataFrame:
    """Select, type and sort the canonical columns of `frame`."""
    missing = [c for c in TRACK_COLUMNS if c not in frame.columns]
    if missing:
        raise KeyError(f"canonical track table lacks columns {missing}")
    out = frame[list(TRACK_COLUMNS)].astype(TRACK_COLUMNS)
    out = out.sort_values(["vehicle_id", "frame"], kind="stable").reset_index(drop=True)
    return out


def empty_tracks() -> pd.DataFrame:
    return pd.DataFrame({c: np.array([], dtype=t) for c, t in TRACK_COLUMNS.items()})
