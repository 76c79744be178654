"""Train / val / test split within one recording (paper §V-A: 7:1:2): by target vehicle id, or
by contiguous time blocks with a gap between them (`split_by=time`, leak-free)."""

import zlib

import numpy as np

from epn_lightning.errors import ConfigValueError

TRAIN, VAL, TEST = 0, 1, 2
SPLIT_NAMES: tuple[str, str, str] = ("train", "val", "test")


def vehicle_split(
    vehicle: np.ndarray, fractions: tuple[float, float, float], seed: int, recording_name: str
) -> np.ndarray:
    """(n,) int8 split (TRAIN/VAL/TEST) of each row's vehicle in one recording.

    The recording's unique vehicle ids are permuted deterministically (seeded by `seed` and the
    recording name); the first fractions[0] of them are train, the next fractions[1] val, the rest
    test. Every row of a vehicle gets the same split.
    """
    frac = _fractions(fractions)
    unique, inverse = np.unique(vehicle, return_inverse=True)
    rng = np.random.default_rng([seed, zlib.crc32(recording_name.encode())])
    position = np.empty(unique.shape[0], dtype=np.int64)
    position[rng.permutation(unique.shape[0])] = np.arange(unique.shape[0])
    bounds = np.round(np.cumsum(frac)[:2] / frac.sum() * unique.shape[0]).astype(np.int64)
    return np.searchsorted(bounds, position, side="right").astype(np.int8)[inverse]


def _fractions(fractions: tuple[float, float, float]) -> np.ndarray:
    frac = np.asarray(fractions, dtype=np.float64)
    if frac.shape != (3,) or np.any(frac < 0) or frac.sum() <= 0:
        raise ConfigValueError("data.preprocess.split", "three non-negative fractions", list(fractions))
    return frac


def time_split(
    frame: np.ndarray, first: int, last: int, fractions: tuple[float, float, float], before: int, after: int
) -> np.ndarray:
    """(n,) int8 split of samples at raw frames `frame` of a recording spanning `first..last`;
    -1 for a sample dropped because its window does not lie inside one block.

    The span is cut into contiguous train, val, test blocks by `fractions`. A sample's window
    is frame - before .. frame + after (history and future); it belongs to a block when its
    window ends at least (before + after) / 2 frames before the block's end and starts as far
    after its start (nothing is kept clear at the recording's ends, or at a boundary that
    coincides with one because a fraction is 0). Windows of two splits are
    therefore at least before + after frames apart: no vehicle's window spans two splits.
    """
    frac = _fractions(fractions)
    span = float(last - first)
    bounds = first + np.cumsum(frac)[:2] / frac.sum() * span  # (2,) train|val, val|test boundaries
    half_gap = (before + after) / 2.0
    # (3,) earliest window start and latest window end per block; a boundary at an end is open
    lo = np.concatenate(([-np.inf], np.where(bounds <= first, -np.inf, bounds + half_gap)))
    hi = np.concatenate((np.where(bounds >= last, np.inf, bounds - half_gap), [np.inf]))
    start, end = frame - before, frame + after
    split = np.full(frame.shape[0], -1, dtype=np.int8)
    for block in range(3):
        inside = (start >= lo[block]) & (end <= hi[block]) & (frac[block] > 0)
        split[inside & (split < 0)] = block
    return split
