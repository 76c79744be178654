"""The one table of model variants (paper Table 4 plus baselines) and the network sizes.

A variant fixes the switches: which input streams are encoded, whether the ego plan tensor is
used, which output head predicts, whether endpoints are corrected, and how the result is
evaluated. Everything else (sizes, k, sigma_T, lr) is configuration.
"""

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

Head = Literal["endpoint", "maneuver", "constant_velocity", "lane_keeping", "plan_following"]
EvalProtocol = Literal["best_of_k", "most_likely", "unimodal"]


@dataclass(frozen=True)
class VariantSpec:
    name: str
    label: str  # human label for tables
    head: Head
    protocol: EvalProtocol
    use_speed: bool = False
    use_accel: bool = False
    use_plan: bool = False
    correction: bool = False  # endpoint head only: D_end refines the CVAE endpoints


VARIANTS: dict[str, VariantSpec] = {
    spec.name: spec
    for spec in (
        VariantSpec("pcs_lstm", "PCS-LSTM", "maneuver", "most_likely", use_plan=True),
        VariantSpec("pcs_lstm_v", "PCS-LSTM (V)", "maneuver", "most_likely", use_speed=True, use_plan=True),
        VariantSpec("pcs_lstm_va", "PCS-LSTM (V+A)", "maneuver", "most_likely", True, True, True),
        VariantSpec("pcs_lstm_vam", "PCS-LSTM (V+A+M)", "maneuver", "best_of_k", True, True, True),
        VariantSpec("epn_r", "EPN (R)", "endpoint", "best_of_k", True, True, True, correction=False),
        VariantSpec("epn", "EPN", "endpoint", "best_of_k", True, True, True, correction=True),
        VariantSpec("constant_velocity", "Constant velocity", "constant_velocity", "unimodal"),
        VariantSpec("cs_lstm", "CS-LSTM", "maneuver", "most_likely"),
        VariantSpec("epn_no_plan", "EPN (no plan)", "endpoint", "best_of_k", True, True, False, True),
        VariantSpec("lane_keeping", "Lane keeping", "lane_keeping", "unimodal"),
        VariantSpec("plan_following", "Plan following (IDM)", "plan_following", "unimodal", use_plan=True),
    )
}
"""Variant name -> switches. CS-LSTM is PCS-LSTM without the plan (position only, most likely).
Lane keeping and plan following (IDM behind the ego's plan for followers) have no parameters."""

ABLATION_VARIANTS: tuple[str, ...] = ("pcs_lstm", "pcs_lstm_v", "pcs_lstm_va", "pcs_lstm_vam", "epn_r", "epn")
BASELINE_VARIANTS: tuple[str, ...] = (
    "constant_velocity",
    "cs_lstm",
    "epn_no_plan",
    "lane_keeping",
    "plan_following",
)

_SWITCHES = ("use_speed", "use_accel", "use_plan", "correction", "protocol")


def get_variant(name: str, overrides: dict[str, Any] | None = None) -> VariantSpec:
    """The spec of `name`, optionally with some switches overridden (unknown names/keys raise)."""
    if name not in VARIANTS:
        raise ValueError(f"unknown model variant {name!r}; expected one of {sorted(VARIANTS)}")
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(_SWITCHES))
    if unknown:
        raise ValueError(f"unknown variant switches {unknown}; allowed: {list(_SWITCHES)}")
    return replace(VARIANTS[name], **overrides)


RESIDUAL_PRIORS: tuple[str, ...] = ("constant_velocity", "smoothed", "lane_keeping")
"""What decoded trajectories are added to with `cv_residual` (models/baselines.py `residual_prior`)."""
PLAN_FUSIONS: tuple[str, ...] = ("grid", "grid_direct")
"""How the encoded plan enters enc: only through its grid cell (paper) or also as the plan LSTM's state."""
PLAN_FRAMES: tuple[str, ...] = ("target", "ego", "residual")
"""Origin of the plan positions the plan LSTM sees: the target at t (paper), the ego at t, or the
target's trajectory prior (TrajectoryModule.plan_input)."""


@dataclass(frozen=True)
class NetConfig:
    """Layer sizes: encoder 64 / decoder 128 from the paper (§V-B), the rest ours, CS-LSTM's or PECNet's."""

    embedding: int = 32  # Linear + LeakyReLU embedding of each input stream
    encoder_hidden: int = 64  # LSTM encoder per stream (paper)
    fused_size: int = 64  # fusion FC output per vehicle = t_nei channels
    dyn_size: int = 32  # enc_dyn
    plan_hidden: int = 64  # ego-plan LSTM = t_plan channels
    conv1_channels: int = 64  # CS-LSTM
    conv2_channels: int = 16  # CS-LSTM
    conv1_kernel: tuple[int, int] = (3, 3)
    conv2_kernel: tuple[int, int] = (3, 1)
    pool_kernel: tuple[int, int] = (2, 1)  # MP1 and MP2
    pool_padding: tuple[int, int] = (1, 0)
    decoder_hidden: int = 128  # LSTM decoder (paper)
    end_hidden: tuple[int, ...] = (8, 16)  # E_end hidden layers (PECNet)
    end_feature: int = 16  # E_end output
    latent_dim: int = 16  # z (PECNet)
    latent_hidden: tuple[int, ...] = (128, 64)  # E_latent hidden layers
    dlatent_hidden: tuple[int, ...] = (256, 128)  # D_latent hidden layers
    dend_hidden: tuple[int, ...] = (256, 128)  # D_end hidden layers
    leaky_slope: float = 0.1  # LeakyReLU slope (CS-LSTM)
    cv_residual: bool = True  # decoders predict the deviation from constant velocity (False: paper form)
    residual_prior: str = "constant_velocity"  # with cv_residual: RESIDUAL_PRIORS
    residual_fit_steps: int = 5  # smoothed / lane_keeping: least-squares velocity of the last n points
    plan_fusion: str = "grid"  # PLAN_FUSIONS: grid (paper) | grid_direct (+ the plan LSTM state in enc)
    plan_frame: str = "target"  # PLAN_FRAMES: origin of the plan LSTM's input; target = paper
    position_scale_m: float = 10.0  # networks see positions / this (see models/scaling.py)
    speed_scale_mps: float = 10.0  # ... speeds / this
    accel_scale_mps2: float = 1.0  # ... accelerations / this
    lateral_classes: int = 3  # keep, left, right
    longitudinal_classes: int = 2  # normal, braking

    def __post_init__(self) -> None:
        if self.residual_prior not in RESIDUAL_PRIORS:
            raise ValueError(
                f"model.net.residual_prior must be one of {RESIDUAL_PRIORS}, got {self.residual_prior!r}"
            )
        if self.plan_frame not in PLAN_FRAMES:
            raise ValueError(f"model.net.plan_frame must be one of {PLAN_FRAMES}, got {self.plan_frame!r}")
        if self.plan_fusion not in PLAN_FUSIONS:
            raise ValueError(f"model.net.plan_fusion must be one of {PLAN_FUSIONS}, got {self.plan_fusion!r}")
        if self.residual_fit_steps < 2:
            raise ValueError(f"model.net.residual_fit_steps must be >= 2, got {self.residual_fit_steps}")

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None) -> "NetConfig":
        """Build from a plain mapping; lists become tuples, unknown keys raise."""
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown model.net settings {unknown}; known: {sorted(known)}")
        return cls(
            **{
                k: tuple(v) if isinstance(v, Sequence) and not isinstance(v, str) else v
                for k, v in values.items()
            }
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


__all__ = [
    "ABLATION_VARIANTS",
    "PLAN_FRAMES",
    "PLAN_FUSIONS",
    "RESIDUAL_PRIORS",
    "BASELINE_VARIANTS",
    "VARIANTS",
    "NetConfig",
    "VariantSpec",
    "get_variant",
]
