"""Trajectory metrics: selection protocols and torchmetrics RMSE / ADE / FDE / miss rate."""

from epn_lightning.metrics.displacement import (
    ADE,
    FDE,
    RMSE,
    EndpointSpread,
    MissRate,
    SampleCount,
    TrajectoryMetrics,
    horizon_key,
    trajectory_metrics,
)
from epn_lightning.metrics.selection import (
    PROTOCOLS,
    Selection,
    pointwise_errors,
    protocol_label,
    select_batch,
    select_trajectory,
)

__all__ = [
    "ADE",
    "EndpointSpread",
    "FDE",
    "PROTOCOLS",
    "RMSE",
    "MissRate",
    "SampleCount",
    "Selection",
    "TrajectoryMetrics",
    "horizon_key",
    "pointwise_errors",
    "protocol_label",
    "select_batch",
    "select_trajectory",
    "trajectory_metrics",
]
