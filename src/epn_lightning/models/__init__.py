"""Models: EPNNet (one network API), its parts (encoder, plan path, heads, priors), the LightningModule.

The names below load their submodule on first use, so importing a torch-free submodule such as
`epn_lightning.models.variants` does not import torch or Lightning.
"""

from epn_lightning.lazy import lazy_getattr

_EXPORTS: dict[str, str] = {
    "SHAPE_HPARAMS": "settings",
    "VARIANTS": "variants",
    "ConstantVelocity": "priors",
    "EPNNet": "net",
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
    "kl_to_standard_normal": "cvae",
    "mlp": "cvae",
    "scatter_to_grid": "social",
}
"""Public name -> the submodule that defines it."""

__all__ = list(_EXPORTS)

__getattr__ = lazy_getattr(__name__, _EXPORTS)
