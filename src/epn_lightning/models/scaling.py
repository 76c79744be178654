"""Input/output normalisation: the networks see metres / position_scale, m/s / speed_scale, ...

Relative positions reach ~150 m over 5 s on a highway; dividing by a fixed scale keeps LSTM
gates and the CVAE's endpoint regression well conditioned. Predictions are multiplied back, so
everything outside the networks (metrics, plots, metrics.json) stays in metres.
"""

from dataclasses import replace

from epn_lightning.data.batch import TrajectoryBatch


def scale_batch(
    batch: TrajectoryBatch, position_scale: float, speed_scale: float, accel_scale: float
) -> TrajectoryBatch:
    """A copy of `batch` with positions, speeds and accelerations divided by their scales."""
    return replace(
        batch,
        hist=batch.hist / position_scale,  # (B, Th, 2)
        fut=batch.fut / position_scale,  # (B, Tf, 2)
        nbr_hist=batch.nbr_hist / position_scale,  # (N, Th, 2)
        plan=batch.plan / position_scale,  # (B, Tf, 2)
        ego_hist=batch.ego_hist / position_scale,  # (B, Th, 2)
        ego_speed=batch.ego_speed / speed_scale,  # (B,)
        hist_speed=batch.hist_speed / speed_scale,
        nbr_speed=batch.nbr_speed / speed_scale,
        hist_accel=batch.hist_accel / accel_scale,
        nbr_accel=batch.nbr_accel / accel_scale,
    )
