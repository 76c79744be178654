"""Models: feature-fusion encoder, endpoint CVAE + correction, decoders, baselines, the LightningModule."""

from epn_lightning.models.baselines import ConstantVelocity
from epn_lightning.models.correction import EndpointCorrection
from epn_lightning.models.cvae import EndpointCVAE, kl_to_standard_normal, mlp
from epn_lightning.models.decoders import ManeuverDecoder, TrajectoryDecoder
from epn_lightning.models.encoder import FeatureFusionEncoder
from epn_lightning.models.history_encoder import HistoryEncoder, StreamEncoder
from epn_lightning.models.module import SHAPE_HPARAMS, TrajectoryModule
from epn_lightning.models.social import SocialConv, SocialPooling, scatter_to_grid
from epn_lightning.models.variants import (
    ABLATION_VARIANTS,
    BASELINE_VARIANTS,
    VARIANTS,
    NetConfig,
    VariantSpec,
    get_variant,
)

__all__ = [
    "ABLATION_VARIANTS",
    "BASELINE_VARIANTS",
    "SHAPE_HPARAMS",
    "VARIANTS",
    "ConstantVelocity",
    "EndpointCVAE",
    "EndpointCorrection",
    "FeatureFusionEncoder",
    "HistoryEncoder",
    "ManeuverDecoder",
    "NetConfig",
    "SocialConv",
    "SocialPooling",
    "StreamEncoder",
    "TrajectoryDecoder",
    "TrajectoryModule",
    "VariantSpec",
    "get_variant",
    "kl_to_standard_normal",
    "mlp",
    "scatter_to_grid",
]
