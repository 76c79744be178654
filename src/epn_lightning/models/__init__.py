"""Models: feature-fusion encoder, endpoint CVAE + correction, decoders, baselines, the LightningModule.

The names below load their submodule on first use, so importing a torch-free submodule such as
`epn_lightning.models.variants` does not import torch or Lightning.
"""

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "ABLATION_VARIANTS": "variants",
    "BASELINE_VARIANTS": "variants",
    "SHAPE_HPARAMS": "module",
    "VARIANTS": "variants",
    "ConstantVelocity": "baselines",
    "EndpointCVAE": "cvae",
    "EndpointCorrection": "correction",
    "FeatureFusionEncoder": "encoder",
    "HistoryEncoder": "history_encoder",
    "ManeuverDecoder": "decoders",
    "NetConfig": "variants",
    "SocialConv": "social",
    "SocialPooling": "social",
    "StreamEncoder": "history_encoder",
    "TrajectoryDecoder": "decoders",
    "TrajectoryModule": "module",
    "VariantSpec": "variants",
    "get_variant": "variants",
    "kl_to_standard_normal": "cvae",
    "mlp": "cvae",
    "scatter_to_grid": "social",
}
"""Public name -> the submodule that defines it."""

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import the submodule defining `name` on first access."""
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
