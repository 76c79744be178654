"""Train / val / test split by target vehicle id within one recording (paper §V-A: 7:1:2)."""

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
    frac = np.asarray(fractions, dtype=np.float64)
    if frac.shape != (3,) or np.any(frac < 0) or frac.sum() <= 0:
        raise ConfigValueError("data.preprocess.split", "three non-negative fractions", list(fractions))
    unique, inverse = np.unique(vehicle, return_inverse=True)
    rng = np.random.default_rng([seed, zlib.crc32(recording_name.encode())])
    position = np.empty(unique.shape[0], dtype=np.int64)
    position[rng.permutation(unique.shape[0])] = np.arange(unique.shape[0])
    bounds = np.round(np.cumsum(frac)[:2] / frac.sum() * unique.shape[0]).astype(np.int64)
    return np.searchsorted(bounds, position, side="right").astype(np.int8)[inverse]
