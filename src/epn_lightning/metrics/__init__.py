"""Trajectory metrics: selection protocols and torchmetrics RMSE / ADE / FDE / miss rate.

The names below load their submodule on first use, so importing the torch-free
`epn_lightning.metrics.names` does not import torch.
"""

from epn_lightning.lazy import lazy_getattr

_EXPORTS: dict[str, str] = {
    "ADE": "displacement",
    "EndpointSpread": "displacement",
    "FDE": "displacement",
    "PROTOCOLS": "names",
    "RMSE": "displacement",
    "MissRate": "displacement",
    "SampleCount": "displacement",
    "Selection": "selection",
    "TrajectoryMetrics": "displacement",
    "horizon_key": "names",
    "pointwise_errors": "selection",
    "protocol_label": "names",
    "select_batch": "selection",
    "select_trajectory": "selection",
    "trajectory_metrics": "displacement",
}
"""Public name -> the submodule that defines it."""

__all__ = list(_EXPORTS)

__getattr__ = lazy_getattr(__name__, _EXPORTS)
