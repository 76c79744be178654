"""How much a counterfactual shift ratio could move with other scenes: the ratio of the shift
error to the no-reaction error (`shift_rmse_m / no_reaction_rmse_m`) and its percentile interval
under a bootstrap that resamples manifest scenes, keeping each scene's pairs together.

A scene's pairs share the ego, its intervention and the traffic around it, so they are not
independent draws; resampling pairs one by one would make the interval too narrow. A handful of
pairs can carry most of the squared error, so on a few dozen scenes the interval is wide.
"""

from typing import Final

import numpy as np

RESAMPLES: Final[int] = 2000
"""Bootstrap resamples of the scenes."""
LEVEL: Final[float] = 0.95
"""Coverage of the percentile interval."""
SEED: Final[int] = 0
"""The resampling's seed: an evaluation gives the same interval every time."""


def shift_ratio(true: np.ndarray, predicted: np.ndarray) -> float | None:
    """RMS(predicted - true) / RMS(true) over the pairs (N,), or None without pairs or reaction."""
    no_reaction = float(np.sum(np.square(true, dtype=np.float64)))
    if true.size == 0 or no_reaction == 0.0:
        return None
    error = float(np.sum(np.square(predicted.astype(np.float64) - true)))
    return float(np.sqrt(error / no_reaction))


def shift_ratio_interval(
    true: np.ndarray,
    predicted: np.ndarray,
    scene: np.ndarray,
    resamples: int = RESAMPLES,
    level: float = LEVEL,
    seed: int = SEED,
) -> tuple[float, float] | None:
    """The `level` percentile interval [low, high] of `shift_ratio` when the scenes (N,) of the
    pairs (true, predicted (N,) shifts) are drawn with replacement, `resamples` times; None with
    fewer than two scenes or no reaction at all. Resamples whose scenes have no reaction are left
    out."""
    scenes, index = np.unique(scene, return_inverse=True)  # (S,), (N,)
    if scenes.size < 2 or shift_ratio(true, predicted) is None:
        return None
    true64 = true.astype(np.float64)
    error_sq = np.bincount(index, np.square(predicted.astype(np.float64) - true64), scenes.size)  # (S,)
    true_sq = np.bincount(index, np.square(true64), scenes.size)  # (S,)
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(scenes.size, np.full(scenes.size, 1.0 / scenes.size), size=resamples)  # (R, S)
    no_reaction = counts @ true_sq  # (R,)
    kept = no_reaction > 0
    ratios = np.sqrt(counts[kept] @ error_sq / no_reaction[kept])  # (R',)
    tail = 100.0 * (1.0 - level) / 2.0
    low, high = np.percentile(ratios, [tail, 100.0 - tail])
    return float(low), float(high)
