"""The settings a model is built from, as typed values: the data shape and the head's settings."""

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from epn_lightning.errors import ConfigValueError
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
"""Data-shape settings stored in every checkpoint; `shape_differences` compares them."""


def shape_differences(
    stored: Mapping[str, Any], data_shape: Mapping[str, Any], ours: str = "checkpoint", theirs: str = "data"
) -> list[str]:
    """One line per data-shape setting (SHAPE_HPARAMS) given in `data_shape` that differs from
    the model's `stored` one: "grid_rows: checkpoint 13, data 25". An unknown key is a ValueError."""
    unknown = sorted(set(data_shape) - set(SHAPE_HPARAMS))
    if unknown:
        raise ValueError(f"unknown data-shape settings {unknown}; known: {list(SHAPE_HPARAMS)}")
    return [
        f"{key}: {ours} {stored.get(key)!r}, {theirs} {value!r}"
        for key, value in data_shape.items()
        if stored.get(key) != value
    ]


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


MODEL_RULES: dict[str, tuple[Any, str]] = {
    "k": (lambda v: v >= 1, "an integer >= 1 (endpoint samples)"),
    "sigma_t": (lambda v: v >= 0, "a latent std >= 0"),
    "selection": (lambda v: v in ("ade", "fde"), "'ade' or 'fde' (the best-of-k rule)"),
    "kl_weight": (lambda v: v >= 0, "a loss weight >= 0"),
    "recon_weight": (lambda v: v >= 0, "a loss weight >= 0"),
    "lr": (lambda v: v >= 0, "a learning rate >= 0"),
    "loss_axis_weights": (
        lambda v: len(v) == 2 and min(v) > 0,
        "two positive numbers (lateral, longitudinal)",
    ),
}
"""model.<key> -> (what a valid value satisfies, what is expected)."""


def check_model_settings(values: Mapping[str, Any], prefix: str = "model") -> None:
    """Refuse model settings that cannot work (ConfigValueError naming `<prefix>.<key>`, e.g.
    `model.k`, or `sampling.k` for epn-eval's sampling); `values` holds some of MODEL_RULES' keys."""
    for key, (ok, expected) in MODEL_RULES.items():
        if key in values and not ok(values[key]):
            raise ConfigValueError(f"{prefix}.{key}", expected, values[key])
