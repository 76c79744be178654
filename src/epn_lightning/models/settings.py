"""The settings a model is built from, as typed values: the data shape and the head's settings."""

from dataclasses import dataclass, fields

from epn_lightning.models.baselines import BaselineConfig
from epn_lightning.models.variants import NetConfig


@dataclass(frozen=True)
class DataShape:
    """The sample shape a model reads (data.preprocess); stored in every checkpoint."""

    history_steps: int
    future_steps: int
    sample_rate_hz: float
    grid_rows: int
    grid_cols: int


SHAPE_HPARAMS: tuple[str, ...] = tuple(f.name for f in fields(DataShape))
"""Data-shape settings stored in every checkpoint; `TrajectoryModule.check_compatible` compares them."""


@dataclass(frozen=True)
class HeadSettings:
    """The model settings a head is built from (model.* in conf/model/_base.yaml)."""

    net: NetConfig
    shape: DataShape
    k: int
    sigma_t: float
    kl_weight: float
    recon_weight: float
    correction_detach: bool
    loss_axis_weights: tuple[float, float]
    baseline: BaselineConfig
