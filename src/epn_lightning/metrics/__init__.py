"""Trajectory metrics: selection protocols and torchmetrics RMSE / ADE / FDE / miss rate."""

from epn_lightning.metrics.displacement import (
    ADE,
    FDE,
    RMSE,
    EndpointSpread,
    MissRate,
    SampleCount,
    horizon_key,
    trajectory_metrics,
)
from epn_lightning.metrics.selection import (
    PROTOCOLS,
    pointwise_errors,
    protocol_label,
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
    "horizon_key",
    "pointwise_errors",
    "protocol_label",
    "select_trajectory",
    "trajectory_metrics",
]
