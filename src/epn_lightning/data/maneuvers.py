"""Manoeuvre labels of target rows (CS-LSTM / PiP rule), vectorised over rows.

Lateral: 0 keep, 1 left change, 2 right change (lane 1 is leftmost, so a rising lane number is
a change to the right). Longitudinal: 0 normal, 1 braking. Class = lat * 2 + lon (6 classes).
"""

import numpy as np

LATERAL_NAMES: tuple[str, ...] = ("keep", "left", "right")
LONGITUDINAL_NAMES: tuple[str, ...] = ("normal", "brake")
MANEUVER_NAMES: tuple[str, ...] = tuple(f"{lat}-{lon}" for lat in LATERAL_NAMES for lon in LONGITUDINAL_NAMES)
"""Names of the six classes, indexed by lat * 2 + lon."""


def lateral_labels(
    rows: np.ndarray, lane: np.ndarray, track_start: np.ndarray, track_end: np.ndarray, window_steps: int
) -> np.ndarray:
    """(n,) int64 lateral labels of `rows`, comparing lanes `window_steps` before and after.

    The window is clipped to the vehicle's track (first/last row).
    """
    fut_end = np.minimum(rows + window_steps, track_end[rows])
    past_start = np.maximum(rows - window_steps, track_start[rows])
    now, after, before = lane[rows], lane[fut_end], lane[past_start]
    right = (after > now) | (now > before)
    left = (after < now) | (now < before)
    return np.where(right, 2, np.where(left, 1, 0)).astype(np.int64)


def window_mean(values: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Mean of `values[first..last]` (inclusive) for each pair, via one cumulative sum."""
    csum = np.concatenate([[0.0], np.cumsum(values, dtype=np.float64)])
    return (csum[last + 1] - csum[first]) / np.maximum(last - first + 1, 1)


def longitudinal_labels(
    rows: np.ndarray,
    speed: np.ndarray,
    track_start: np.ndarray,
    track_end: np.ndarray,
    past_steps: int,
    future_steps: int,
    ratio: float,
) -> np.ndarray:
    """(n,) int64: 1 (braking) where mean speed over rows t+1..t+future_steps is below
    `ratio` x mean speed over rows t-past_steps+1..t (both clipped to the track), else 0."""
    past = window_mean(speed, np.maximum(rows - past_steps + 1, track_start[rows]), rows)
    fut_last = np.minimum(rows + future_steps, track_end[rows])
    fut_first = np.minimum(rows + 1, fut_last)
    future = window_mean(speed, fut_first, fut_last)
    return (future < ratio * past).astype(np.int64)


def maneuver_class(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """(n,) class index lat * 2 + lon in 0..5 (see MANEUVER_NAMES)."""
    return np.asarray(lat, dtype=np.int64) * 2 + np.asarray(lon, dtype=np.int64)
