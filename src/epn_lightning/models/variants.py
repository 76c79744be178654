"""The model variants (paper Table 4 plus baselines), read from conf/model/, and the network sizes.

A variant is its conf/model/<variant>.yaml: label, table row, which input streams are encoded
(`inputs`, the ego plan tensor among them), the output head (`head`, a `_target_` in
models/heads.py with its own settings, e.g. the endpoint correction) and how the modes are
scored (`protocol`). Everything else (sizes, k, sigma_T, lr) is the shared conf/model/_base.yaml.
`VARIANTS` is read from those files, so the sweep list (`experiment=ablation` globs the group)
and the report's labels cannot disagree with them. Checkpoints store the variant name and its
spec; a checkpoint written before the spec was stored gets it from the variant's file.
"""

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal, get_args

from omegaconf import OmegaConf

from epn_lightning.conf_path import CONFIG_DIR, yaml_defaults
from epn_lightning.errors import ConfigValueError, choice_text

_NET = yaml_defaults("model/_base.yaml", "net")
"""The network sizes' defaults: conf/model/_base.yaml `net` (the one place they are written)."""

EvalProtocol = Literal["best_of_k", "most_likely", "unimodal"]
PROTOCOLS: tuple[str, ...] = get_args(EvalProtocol)


@dataclass(frozen=True)
class VariantSpec:
    name: str
    label: str  # human label for tables
    head_config: Mapping[str, Any]  # {_target_: models.heads class, its own arguments}
    protocol: EvalProtocol
    use_speed: bool = False
    use_accel: bool = False
    use_plan: bool = False
    row: int = 0  # position in Table 4 and the report tables
    net: Mapping[str, Any] = field(default_factory=dict)  # model.net settings its conf/model file sets

    @property
    def head_target(self) -> str:
        """The head's class as `head._target_` names it (module.Class)."""
        target = str(self.head_config.get("_target_", ""))
        if "." not in target:
            raise ConfigValueError("model.head._target_", "a head class, as module.Class", target)
        return target

    @property
    def head_class(self) -> str:
        """The head's class name (EndpointHead, ManeuverHead, RuleHead, or a head of your own)."""
        return self.head_target.rpartition(".")[2]

    @property
    def head_name(self) -> str:
        """Short head name: endpoint, maneuver, or the rule of a RuleHead (constant_velocity, ...)."""
        cls = self.head_class
        if cls == "RuleHead":
            return str(self.head_config.get("rule", "constant_velocity"))
        return cls.removesuffix("Head").lower()

    @property
    def correction(self) -> bool:
        """Endpoint head only: D_end refines the CVAE endpoints."""
        return bool(self.head_config.get("correction", False))

    @property
    def is_baseline(self) -> bool:
        """A no-learning rule (RuleHead): trained by nothing, evaluated directly."""
        return self.head_class == "RuleHead"

    def as_config(self) -> dict[str, Any]:
        """The model-config keys that make this variant (what conf/model/<variant>.yaml sets)."""
        return {
            "variant": self.name,
            "label": self.label,
            "row": self.row,
            "inputs": {"speed": self.use_speed, "accel": self.use_accel, "plan": self.use_plan},
            "head": dict(self.head_config),
            "protocol": self.protocol,
            "net": dict(self.net),
        }


def spec_from_config(name: str, values: Mapping[str, Any]) -> VariantSpec:
    """The spec of a variant from its model-config keys (label, row, inputs, head, protocol, and
    the `net` values its file sets)."""
    inputs = dict(values.get("inputs") or {})
    unknown = sorted(set(inputs) - {"speed", "accel", "plan"})
    if unknown:
        raise ConfigValueError("model.inputs", "streams among speed, accel, plan", unknown)
    protocol = str(values.get("protocol"))
    if protocol not in PROTOCOLS:
        raise ConfigValueError("model.protocol", choice_text(PROTOCOLS), protocol)
    head = dict(values.get("head") or {})
    spec = VariantSpec(
        name=name,
        label=str(values.get("label") or name),
        head_config=head,
        protocol=protocol,  # type: ignore[arg-type]
        use_speed=bool(inputs.get("speed", False)),
        use_accel=bool(inputs.get("accel", False)),
        use_plan=bool(inputs.get("plan", False)),
        row=int(values.get("row") or 0),
        net=dict(values.get("net") or {}),
    )
    spec.head_class  # noqa: B018 - validates head._target_
    return spec


def load_variants(model_dir: Path = Path(CONFIG_DIR) / "model") -> dict[str, VariantSpec]:
    """Every conf/model/<variant>.yaml (not `_base`) as a spec, in table-row order."""
    specs = []
    for path in sorted(model_dir.glob("*.yaml")):
        if path.stem.startswith("_"):
            continue
        values = OmegaConf.to_container(OmegaConf.load(path))
        assert isinstance(values, dict)
        if values.get("variant") != path.stem:
            raise ValueError(
                f"{path}: variant must be the file's name {path.stem!r}, got {values.get('variant')!r}"
            )
        specs.append(spec_from_config(path.stem, values))
    return {spec.name: spec for spec in sorted(specs, key=lambda s: (s.row, s.name))}


VARIANTS: dict[str, VariantSpec] = load_variants()
"""Variant name -> spec, from conf/model/. CS-LSTM is PCS-LSTM without the plan (position only,
most likely). Lane keeping and plan following (IDM behind the ego's plan for followers) have no
parameters."""

ResidualPrior = Literal["constant_velocity", "smoothed", "lane_keeping", "newell"]
PlanFusion = Literal["grid", "grid_direct"]
PlanFrame = Literal["target", "residual", "ego_deviation"]
PlanConditioning = Literal["paper", "causal", "time_causal"]
PlanGainSignal = Literal["deviation", "newell", "both"]
ReactionModel = Literal["newell", "krauss"]
ReactionFreePath = Literal["prior", "network"]
RESIDUAL_PRIORS: tuple[str, ...] = get_args(ResidualPrior)
"""What decoded trajectories are added to with `cv_residual` (models/baselines.py `residual_prior`)."""
PLAN_FUSIONS: tuple[str, ...] = get_args(PlanFusion)
"""How the encoded plan enters enc: only through its grid cell (paper) or also as the plan LSTM's state."""
PLAN_FRAMES: tuple[str, ...] = get_args(PlanFrame)
PLAN_CONDITIONINGS: tuple[str, ...] = get_args(PlanConditioning)
"""Origin of the plan positions the plan LSTM sees: the target at t (paper), the target's
trajectory prior, or the ego's own constant-velocity extrapolation (models/plan/frames.py).
Who sees the plan: every target (paper) or those that can react to it (models/plan/causal.py)."""
PLAN_GAIN_SIGNALS: tuple[str, ...] = get_args(PlanGainSignal)
"""What the plan gain's delayed terms read: the ego's deviation a delay later, Newell's reaction
to it, or both (models/plan/gain.py)."""
REACTION_MODELS: tuple[str, ...] = get_args(ReactionModel)
"""The car-following reaction to the plan the gain reads: Newell's (models/plan/newell.py) or
Krauss's safe speed (models/plan/krauss.py)."""
REACTION_FREE_PATHS: tuple[str, ...] = get_args(ReactionFreePath)
"""The path a reacting target would follow if the ego let it: its trajectory prior, or the
network's own prediction under the ego's constant velocity (models/plan/path.py)."""


@dataclass(frozen=True)
class NetConfig:
    """Layer sizes: encoder 64 / decoder 128 from the paper (§V-B), the rest ours, CS-LSTM's or PECNet's."""

    embedding: int = _NET["embedding"]  # Linear + LeakyReLU embedding of each input stream
    encoder_hidden: int = _NET["encoder_hidden"]  # LSTM encoder per stream (paper)
    fused_size: int = _NET["fused_size"]  # fusion FC output per vehicle = t_nei channels
    dyn_size: int = _NET["dyn_size"]  # enc_dyn
    plan_hidden: int = _NET["plan_hidden"]  # ego-plan LSTM = t_plan channels
    conv1_channels: int = _NET["conv1_channels"]  # CS-LSTM
    conv2_channels: int = _NET["conv2_channels"]  # CS-LSTM
    conv1_kernel: tuple[int, int] = tuple(_NET["conv1_kernel"])
    conv2_kernel: tuple[int, int] = tuple(_NET["conv2_kernel"])
    pool_kernel: tuple[int, int] = tuple(_NET["pool_kernel"])  # MP1 and MP2
    pool_padding: tuple[int, int] = tuple(_NET["pool_padding"])
    decoder_hidden: int = _NET["decoder_hidden"]  # LSTM decoder (paper)
    end_hidden: tuple[int, ...] = tuple(_NET["end_hidden"])  # E_end hidden layers (PECNet)
    end_feature: int = _NET["end_feature"]  # E_end output
    latent_dim: int = _NET["latent_dim"]  # z (PECNet)
    latent_hidden: tuple[int, ...] = tuple(_NET["latent_hidden"])  # E_latent hidden layers
    dlatent_hidden: tuple[int, ...] = tuple(_NET["dlatent_hidden"])  # D_latent hidden layers
    dend_hidden: tuple[int, ...] = tuple(_NET["dend_hidden"])  # D_end hidden layers
    leaky_slope: float = _NET["leaky_slope"]  # LeakyReLU slope (CS-LSTM)
    cv_residual: bool = _NET[
        "cv_residual"
    ]  # decoders predict the deviation from constant velocity (False: paper form)
    residual_prior: ResidualPrior = _NET["residual_prior"]  # with cv_residual: RESIDUAL_PRIORS
    residual_fit_steps: int = _NET[
        "residual_fit_steps"
    ]  # smoothed / lane_keeping: least-squares velocity of the last n points
    newell_delay_s: float = _NET[
        "newell_delay_s"
    ]  # residual_prior=newell: a follower repeats the ego's plan this much later
    follower_gate_lateral_m: float | None = _NET[
        "follower_gate_lateral_m"
    ]  # ... only if less than this beside the ego at t (m); None = every follower
    lateral_decay_s: float = _NET[
        "lateral_decay_s"
    ]  # lane_keeping / newell priors: time constant of the lateral velocity's decay (s); 0 = held
    plan_fusion: PlanFusion = _NET[
        "plan_fusion"
    ]  # PLAN_FUSIONS: grid (paper) | grid_direct (+ plan state in enc)
    plan_frame: PlanFrame = _NET["plan_frame"]  # PLAN_FRAMES: origin of the plan LSTM's input; target = paper
    plan_gain: bool = _NET[
        "plan_gain"
    ]  # a learned gain on the ego's deviation added to the prior (models/plan/gain.py)
    plan_gain_cut_in: bool = _NET[
        "plan_gain_cut_in"
    ]  # the gain also reacts to the plan entering the target's lane (gated conditionings only)
    plan_gain_signal: PlanGainSignal = _NET[
        "plan_gain_signal"
    ]  # PLAN_GAIN_SIGNALS: what the gain's delayed terms read: deviation | newell (Newell's reaction) | both
    newell_reaction_fixed: bool = _NET[
        "newell_reaction_fixed"
    ]  # Newell's reaction also added to the prior at gain 1, outside the learnt gain
    newell_spacing_m: float = _NET[
        "newell_spacing_m"
    ]  # plan_gain_signal=newell: the ego-target spacing at which Newell's follower is held (m)
    reaction_model: ReactionModel = _NET[
        "reaction_model"
    ]  # REACTION_MODELS: the car-following reaction the gain reads: newell | krauss (models/plan/krauss.py)
    krauss_tau_s: float = _NET["krauss_tau_s"]  # reaction_model=krauss: the follower's headway (s)
    krauss_decel_mps2: float = _NET["krauss_decel_mps2"]  # ... its and the ego's assumed braking (m/s^2)
    krauss_accel_mps2: float = _NET["krauss_accel_mps2"]  # ... its largest acceleration (m/s^2)
    krauss_emergency_mps2: float = _NET["krauss_emergency_mps2"]  # ... its largest braking (m/s^2)
    krauss_headroom_mps: float = _NET[
        "krauss_headroom_mps"
    ]  # ... the speed its free path gains over its own (m/s)
    krauss_tau_learnt: bool = _NET[
        "krauss_tau_learnt"
    ]  # ... each target's headway learnt from enc, krauss_tau_s times a factor in [1/2, 2]
    reaction_free_path: ReactionFreePath = _NET[
        "reaction_free_path"
    ]  # REACTION_FREE_PATHS: the reaction's free path: prior | network (time_causal only)
    plan_conditioning: PlanConditioning = _NET[
        "plan_conditioning"
    ]  # PLAN_CONDITIONINGS: paper (every target sees the plan) | causal (only those it can reach)
    position_scale_m: float = _NET[
        "position_scale_m"
    ]  # networks see positions / this (see models/scaling.py)
    speed_scale_mps: float = _NET["speed_scale_mps"]  # ... speeds / this
    accel_scale_mps2: float = _NET["accel_scale_mps2"]  # ... accelerations / this
    lateral_classes: int = _NET["lateral_classes"]  # keep, left, right
    longitudinal_classes: int = _NET["longitudinal_classes"]  # normal, braking

    def __post_init__(self) -> None:
        for key, allowed in (
            ("residual_prior", RESIDUAL_PRIORS),
            ("plan_frame", PLAN_FRAMES),
            ("plan_fusion", PLAN_FUSIONS),
            ("plan_conditioning", PLAN_CONDITIONINGS),
            ("plan_gain_signal", PLAN_GAIN_SIGNALS),
            ("reaction_model", REACTION_MODELS),
            ("reaction_free_path", REACTION_FREE_PATHS),
        ):
            if getattr(self, key) not in allowed:
                raise ConfigValueError(f"model.net.{key}", choice_text(allowed), getattr(self, key))
        if self.plan_gain_cut_in and self.plan_conditioning == "paper":
            raise ConfigValueError(
                "model.net.plan_gain_cut_in",
                "false under plan_conditioning=paper (the cut-in term needs the reaction gate of "
                "causal or time_causal)",
                self.plan_gain_cut_in,
            )
        if not self.newell_spacing_m > 0:
            raise ConfigValueError(
                "model.net.newell_spacing_m", "a spacing in metres > 0", self.newell_spacing_m
            )
        for key in ("krauss_tau_s", "krauss_decel_mps2", "krauss_accel_mps2", "krauss_emergency_mps2"):
            if not getattr(self, key) > 0:
                unit = "seconds" if key.endswith("_s") else "m/s^2"
                raise ConfigValueError(f"model.net.{key}", f"a value in {unit} > 0", getattr(self, key))
        if self.krauss_headroom_mps < 0:
            raise ConfigValueError(
                "model.net.krauss_headroom_mps", "a speed in m/s >= 0", self.krauss_headroom_mps
            )
        if self.krauss_tau_learnt and self.reaction_model != "krauss":
            raise ConfigValueError(
                "model.net.krauss_tau_learnt",
                "false unless reaction_model=krauss (only Krauss's reaction has a headway)",
                self.krauss_tau_learnt,
            )
        if self.reaction_free_path == "network" and self.plan_conditioning != "time_causal":
            raise ConfigValueError(
                "model.net.reaction_free_path",
                "prior unless plan_conditioning=time_causal (only there is the network's "
                "prediction free of the plan, read under the ego's constant velocity; network is "
                "the default, so with causal or paper conditioning also set "
                "model.net.reaction_free_path=prior, as experiment=causal and model=epn_paper do)",
                self.reaction_free_path,
            )
        if self.newell_delay_s < 0:
            raise ConfigValueError("model.net.newell_delay_s", "a delay in seconds >= 0", self.newell_delay_s)
        if self.follower_gate_lateral_m is not None and not self.follower_gate_lateral_m > 0:
            raise ConfigValueError(
                "model.net.follower_gate_lateral_m",
                "a lateral offset in metres > 0, or null",
                self.follower_gate_lateral_m,
            )
        if self.lateral_decay_s < 0:
            raise ConfigValueError(
                "model.net.lateral_decay_s", "a time constant in seconds >= 0", self.lateral_decay_s
            )
        if self.residual_fit_steps < 2:
            raise ConfigValueError("model.net.residual_fit_steps", "an integer >= 2", self.residual_fit_steps)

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
    "PROTOCOLS",
    "PLAN_FRAMES",
    "PLAN_CONDITIONINGS",
    "PLAN_FUSIONS",
    "PLAN_GAIN_SIGNALS",
    "REACTION_MODELS",
    "RESIDUAL_PRIORS",
    "VARIANTS",
    "NetConfig",
    "VariantSpec",
    "load_variants",
    "spec_from_config",
]
