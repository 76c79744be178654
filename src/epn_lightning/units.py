"""Unit conversions and fixed geometry: the single source of truth for constants."""

from typing import Final

from epn_lightning.conf_path import yaml_defaults

FT_TO_M: Final[float] = 0.3048
"""One international foot in metres (NGSIM is recorded in feet)."""

NGSIM_FRAME_RATE_HZ: Final[float] = 10.0
SAMPLE_RATE_HZ: Final[float] = float(yaml_defaults("data/_base.yaml", "preprocess")["sample_rate_hz"])
"""Every dataset is downsampled to this rate before samples are cut (paper §V-A); its one
default is conf/data/_base.yaml `preprocess.sample_rate_hz`."""

HORIZONS_S: Final[tuple[int, ...]] = (1, 2, 3, 4, 5)
"""Evaluation horizons in seconds; step index = horizon * SAMPLE_RATE_HZ - 1."""

MISS_THRESHOLD_M: Final[float] = 2.0
"""A prediction misses when its FDE at the last horizon exceeds this distance."""


def feet_to_metres(value_ft: float) -> float:
    """Convert feet (or ft/s, ft/s²) to metres (m/s, m/s²)."""
    return value_ft * FT_TO_M


def horizon_step(horizon_s: float, rate_hz: float = SAMPLE_RATE_HZ) -> int:
    """Zero-based index of the future step at `horizon_s` seconds (1 s at 5 Hz -> 4)."""
    return round(horizon_s * rate_hz) - 1
