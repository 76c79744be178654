"""Physical bounds and plausibility counts of raw trajectories.

Bounds (canonical units; the readers convert them to their file's units): a value beyond one is
refused with file, line and column, since no vehicle on a highway does it and the cache would
hold nonsense:
- speed |v| <= MAX_SPEED_M_S (100 m/s = 360 km/h);
- acceleration |a| <= MAX_ACCEL_M_S2 (30 m/s², about 3 g);
- lateral position |x| <= MAX_LATERAL_M (100 m from the road's reference edge);
- longitudinal position |y| <= MAX_LONGITUDINAL_M (100 km).
Readable but suspicious values (Lane_ID <= 0, negative speeds, vehicles driving against their
direction, metadata that disagree with the tracks) are warned about and counted: each count
goes into `Recording.checks` and from there into prepare_summary.json (`plausibility`).
"""

import warnings
from collections.abc import Iterable, Mapping

import numpy as np
import pandas as pd

from epn_lightning.data.errors import PlausibilityWarning
from epn_lightning.data.rawchecks import require
from epn_lightning.data.rawio import TextSource

MAX_SPEED_M_S = 100.0
MAX_ACCEL_M_S2 = 30.0
MAX_LATERAL_M = 100.0
MAX_LONGITUDINAL_M = 100_000.0


def require_within(src: TextSource, values: pd.DataFrame, column: str, limit: float, unit: str) -> None:
    """Raise at the first row of `values` whose |column| exceeds `limit` (in the file's `unit`)."""
    ok = np.abs(values[column].to_numpy(dtype=np.float64)) <= limit
    require(src, values, ok, column, f"|{column}| <= {limit:.4g} {unit} (physical bound)")


def count_and_warn(src: TextSource, values: pd.DataFrame, bad: np.ndarray, what: str) -> int:
    """Warn once, naming the file, the first offending line and how many rows are `what`;
    returns that count (0: no warning)."""
    hits = np.flatnonzero(np.asarray(bad, dtype=bool))
    if hits.size == 0:
        return 0
    first = src.where(int(values.index[hits[0]]))
    warnings.warn(f"{src.path}: {hits.size} rows with {what} (first at {first})", PlausibilityWarning, 3)
    return int(hits.size)


def total_checks(checks: Iterable[Mapping[str, int]]) -> dict[str, int]:
    """Sum of the per-recording counts, every key present."""
    out: dict[str, int] = {}
    for entry in checks:
        for key, value in entry.items():
            out[key] = out.get(key, 0) + int(value)
    return dict(sorted(out.items()))


def position_jumps(
    frame: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    same: np.ndarray,
    frame_rate: float,
    speed_limit: float,
    slack: float,
) -> np.ndarray:
    """(R-1,) True where row i+1 continues row i's vehicle (`same`, (R-1,)) but lies farther from
    it than `speed_limit` allows in the elapsed frames plus `slack`: rows (R,) sorted by (vehicle,
    frame), positions, speed limit and slack in the file's units."""
    limit = speed_limit * np.diff(frame) / frame_rate + slack  # (R-1,)
    return same & (np.hypot(np.diff(x), np.diff(y)) > limit)


def split_track_ids(vid: np.ndarray, same: np.ndarray, new: np.ndarray, top: int) -> np.ndarray:
    """(R,) vehicle ids after splitting tracks: rows sorted by (vehicle, time), `same` (R-1,)
    whether row i+1 continues row i's vehicle, `new` (R,) where a split-off track starts. Each
    split-off track gets the next id above `top` (the largest id in use), in row order."""
    counter = np.cumsum(new)  # (R,) split-off tracks started so far
    vehicle_start = np.ones(vid.shape[0], dtype=bool)
    vehicle_start[1:] = ~same
    base = np.maximum.accumulate(np.where(vehicle_start, counter, 0))
    return np.where(counter > base, top + counter, vid)
