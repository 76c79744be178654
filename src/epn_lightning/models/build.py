"""From model settings to a network: the variant's spec, the checks a model config must pass
(run once at the door by schemas.py, and again when a module is built outside Hydra), and
`build_network`."""

import importlib
import inspect
import typing
from collections.abc import Mapping
from typing import Any

from epn_lightning.errors import ConfigValueError
from epn_lightning.models.heads import TrajectoryHead
from epn_lightning.models.net import EPNNet
from epn_lightning.models.plan.newell import newell_delay_steps
from epn_lightning.models.priors import PLAN_PRIORS
from epn_lightning.models.settings import HeadSettings
from epn_lightning.models.variants import VARIANTS, NetConfig, VariantSpec, spec_from_config


def variant_spec(variant: str, given: Mapping[str, Any]) -> VariantSpec:
    """The spec of a model: the variant's conf/model file (VARIANTS), with the spec keys the
    config or checkpoint gives (label, row, inputs, head, protocol) on top. A variant outside
    conf/model/ must give inputs, head and protocol itself."""
    values = {key: value for key, value in given.items() if value is not None}
    if variant in VARIANTS:
        values = {**VARIANTS[variant].as_config(), **values}
    elif not {"inputs", "head", "protocol"} <= set(values):
        raise ValueError(
            f"unknown model variant {variant!r}; expected one of {sorted(VARIANTS)}, "
            "or a model config that sets inputs, head and protocol"
        )
    return spec_from_config(variant, values)


def head_class(spec: VariantSpec) -> type[TrajectoryHead]:
    """The class `head._target_` names (imported as Hydra would), which must be a TrajectoryHead:
    models/heads.py's EndpointHead, ManeuverHead, RuleHead, or a head of your own package."""
    module_name, _, name = spec.head_target.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), name, None)
    except ImportError:
        cls = None
    if not (isinstance(cls, type) and issubclass(cls, TrajectoryHead)):
        raise ConfigValueError(
            "model.head._target_",
            "an importable TrajectoryHead class (e.g. epn_lightning.models.heads.EndpointHead)",
            spec.head_target,
        )
    return cls


def head_arguments(spec: VariantSpec) -> dict[str, Any]:
    """The head's own settings (model.head without _target_), after refusing those the head
    class does not take or of the wrong type (ConfigValueError naming `model.head.<key>`): e.g.
    `correction: "no"`, which would otherwise count as true."""
    cls = head_class(spec)
    parameters = inspect.signature(cls.__init__).parameters
    hints = typing.get_type_hints(cls.__init__)
    own = {key: value for key, value in spec.head_config.items() if key != "_target_"}
    reserved = ("self", "settings", "enc_size")
    for key, value in own.items():
        if key not in parameters or key in reserved:
            known = [name for name in parameters if name not in reserved]
            raise ConfigValueError(f"model.head.{key}", f"a setting of {cls.__name__} ({known})", key)
        wanted = hints.get(key)
        if wanted in (bool, int, float, str) and not _is_plain(value, wanted):
            raise ConfigValueError(f"model.head.{key}", f"a {wanted.__name__}", value)
    return own


def _is_plain(value: Any, wanted: type) -> bool:
    """Whether a config value is of a plain type: a bool is no number, an int is a float."""
    if isinstance(value, bool):
        return wanted is bool
    return isinstance(value, wanted) or (wanted is float and isinstance(value, int))


def check_prior_inputs(spec: VariantSpec, net: NetConfig, history_steps: int, sample_rate_hz: float) -> None:
    """A variant without the plan input must not see the plan through its trajectory prior, and
    Newell's delay (the newell prior, the newell_following rule, the gain's Newell reaction) must
    fall inside the history."""
    reads_plan = net.cv_residual and net.residual_prior in PLAN_PRIORS
    if reads_plan and not spec.use_plan:
        raise ConfigValueError(
            "model.net.residual_prior",
            f"a prior that does not read the ego's plan for {spec.name!r}, whose inputs leave it out",
            net.residual_prior,
            hint="compare against lane_keeping, the same rule without the plan",
        )
    newell_gain = spec.use_plan and (
        net.newell_reaction_fixed or (net.plan_gain and net.plan_gain_signal != "deviation")
    )
    uses_newell = reads_plan or newell_gain or spec.head_config.get("rule") == "newell_following"
    if uses_newell and newell_delay_steps(net.newell_delay_s, sample_rate_hz) >= history_steps:
        raise ConfigValueError(
            "model.net.newell_delay_s",
            f"a delay shorter than the history ({history_steps} steps at {sample_rate_hz:g} Hz)",
            net.newell_delay_s,
        )


def check_plan_reaches(spec: VariantSpec, net: NetConfig) -> None:
    """Under `time_causal` the plan reaches a learnt model's prediction only through the plan gain
    or Newell's fixed reaction (enc reads the ego's constant velocity): a variant with the plan
    input and neither would ignore the plan, so it is refused."""
    if not (spec.use_plan and not spec.is_baseline and net.plan_conditioning == "time_causal"):
        return
    if not (net.plan_gain or net.newell_reaction_fixed):
        raise ConfigValueError(
            "model.net.plan_gain",
            "true under plan_conditioning=time_causal (with neither the gain nor "
            "newell_reaction_fixed the model would not read the plan)",
            net.plan_gain,
            hint="set model.net.plan_conditioning=causal or paper to condition enc on the plan",
        )


def check_net_for_variant(
    spec: VariantSpec, net: NetConfig, history_steps: int, sample_rate_hz: float
) -> None:
    """Every check of `model.net` that needs the variant's spec: its prior's inputs and Newell's
    delay (`check_prior_inputs`), and the plan reaching a time-causal model (`check_plan_reaches`)."""
    check_prior_inputs(spec, net, history_steps, sample_rate_hz)
    check_plan_reaches(spec, net)


def build_network(spec: VariantSpec, settings: HeadSettings) -> EPNNet:
    """The variant's EPNNet, after the checks that need the spec (prior inputs, head settings)."""
    check_net_for_variant(spec, settings.net, settings.shape.history_steps, settings.shape.sample_rate_hz)
    return EPNNet(spec, settings, head_class(spec), head_arguments(spec))
