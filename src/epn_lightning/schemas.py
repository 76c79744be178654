"""Structured-config schemas of the `model`, `data` and `trainer` groups (Hydra's ConfigStore).

Each schema is generated from the signature it configures, so no key or default is restated:
TrajectoryModule.__init__ (model), NetConfig (model.net), TrajectoryDataModule.__init__ (data),
PreprocessConfig / GridConfig (data.preprocess), lightning's Trainer.__init__ (trainer). The
values themselves live in the YAML files (conf/model/_base.yaml, conf/data/_base.yaml,
conf/trainer/cpu.yaml), which name the schema first in their defaults list (`_schema`).

- At compose time OmegaConf checks every value's type (`model.k=6.5` is refused) and every key
  (a typo is refused).
- `validate_config(cfg)`, called by every console script before anything is read, builds each
  schema's dataclass, whose `__post_init__` checks the values: choices (protocol, selection,
  kinematics, grid.kind, split_by, sampler, net.residual_prior / plan_frame / plan_fusion),
  ranges (k >= 1, sigma_T >= 0, ...), the sample rate dividing the dataset's frame rate, and
  the split fractions summing to 1. A wrong value is a ConfigValueError naming its key.
"""

import inspect
import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import field, fields, is_dataclass, make_dataclass
from typing import Any, Literal, Optional, Union

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from epn_lightning.errors import ConfigValueError, choice_text

SCHEMA_NAME = "_schema"
"""Name of each group's schema in the ConfigStore (`defaults: [_schema, _self_]`)."""

NOMINAL_FRAME_RATE_HZ: dict[str, float] = {"ngsim": 10.0, "highd": 25.0}
"""Frame rate of each dataset as published; the sample rate must divide it (checked per file too)."""

Check = Callable[[dict[str, Any]], None]


def _config_type(annotation: Any) -> tuple[Any, tuple[str, ...] | None]:
    """(the OmegaConf field type, the allowed strings of a Literal or None) of an annotation."""
    if annotation in (int, float, bool, str):
        return annotation, None
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Literal:
        return str, tuple(str(a) for a in args)
    if origin in (Union, types.UnionType):
        present = [a for a in args if a is not type(None)]
        if len(present) == 1:
            inner, choices = _config_type(present[0])
            return (Optional[inner] if inner is not Any else Any), choices  # noqa: UP045 - OmegaConf
        return Any, None
    if origin in (tuple, list, Sequence) or annotation in (tuple, list):
        items = {a for a in args if a is not Ellipsis}
        item = items.pop() if len(items) == 1 else Any
        return typing.List[item if item in (int, float, bool, str) else Any], None  # noqa: UP006 - OmegaConf
    return Any, None


def _schema(
    name: str,
    annotated: Sequence[tuple[str, Any, Any]],
    nested: Mapping[str, type],
    check: Check | None,
    prefix: str,
    extra: Sequence[tuple[str, Any, Any]] = (),
    untyped: tuple[str, ...] = (),
) -> type:
    """A dataclass with one field per (key, annotation, default); default MISSING = the YAML must
    set it. Its __post_init__ checks Literal choices, then `check` on the plain values."""
    specs: list[tuple[str, Any, Any]] = []
    choices: dict[str, tuple[str, ...]] = {}
    for key, annotation, default in annotated:
        if key in nested:
            specs.append((key, nested[key], field(default_factory=nested[key])))
            continue
        kind, allowed = (Any, None) if key in untyped else _config_type(annotation)
        if allowed:
            choices[key] = allowed
        value = default if isinstance(default, (int, float, bool, str, type(None))) else None
        specs.append((key, kind, field(default=MISSING if default is inspect.Parameter.empty else value)))
    specs.extend((key, kind, field(default=default)) for key, kind, default in extra)

    def post_init(self: Any) -> None:
        if any(getattr(self, f.name) is MISSING for f in fields(self)):
            return  # the bare schema (no values yet): OmegaConf.to_object refuses missing values
        for key, allowed in choices.items():
            value = getattr(self, key)
            if value is not None and str(value) not in allowed:
                raise ConfigValueError(f"{prefix}{key}", choice_text(allowed), value)
        if check is not None:
            check({f.name: _plain(getattr(self, f.name)) for f in fields(self)})

    return make_dataclass(name, specs, namespace={"__post_init__": post_init})


def _plain(value: Any) -> Any:
    if is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, DictConfig):
        return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _from_dataclass(cls: type) -> list[tuple[str, Any, Any]]:
    hints = typing.get_type_hints(cls)
    return [(f.name, hints[f.name], inspect.Parameter.empty) for f in fields(cls)]


def _from_signature(
    function: Callable[..., Any], skip: tuple[str, ...] = ("self",)
) -> list[tuple[str, Any, Any]]:
    hints = typing.get_type_hints(function)
    out = []
    for name, parameter in inspect.signature(function).parameters.items():
        if name in skip or parameter.kind in (parameter.VAR_KEYWORD, parameter.VAR_POSITIONAL):
            continue
        out.append((name, hints.get(name, Any), parameter.default))
    return out


# ---- the checks (they call the runtime classes' own validation: one rule, one place) ---------


def _check_net(values: dict[str, Any]) -> None:
    from epn_lightning.models.variants import NetConfig

    NetConfig.from_dict(values)


def _check_model(values: dict[str, Any]) -> None:
    from epn_lightning.models.module import (
        check_head_arguments,
        check_model_settings,
        check_prior_inputs,
        variant_spec,
    )
    from epn_lightning.models.variants import NetConfig

    given = {key: values.get(key) for key in ("label", "row", "inputs", "head", "protocol")}
    try:
        spec = variant_spec(str(values["variant"]), given, values.get("switches"))
    except ConfigValueError:
        raise
    except ValueError as error:
        raise ConfigValueError("model.variant", "a variant of conf/model/", str(error)) from None
    check_head_arguments(spec)
    check_model_settings(values)
    net = NetConfig.from_dict(values.get("net") or {})
    check_prior_inputs(
        spec,
        net.cv_residual,
        net.residual_prior,
        net.newell_delay_s,
        int(values["history_steps"]),
        float(values["sample_rate_hz"]),
    )


def _check_grid(values: dict[str, Any]) -> None:
    for key in ("rows", "cols"):
        if values[key] < 1:
            raise ConfigValueError(f"data.preprocess.grid.{key}", "an integer >= 1", values[key])
    for key in ("cell_length_ft", "cell_width_ft"):
        if not values[key] > 0:
            raise ConfigValueError(f"data.preprocess.grid.{key}", "a positive length (ft)", values[key])


def _check_preprocess(values: dict[str, Any]) -> None:
    from epn_lightning.data.datamodule import as_preprocess_config, validate_preprocess

    validate_preprocess(as_preprocess_config(values))
    split = values["split"]
    if not math.isclose(sum(split), 1.0, abs_tol=1e-6):
        raise ConfigValueError("data.preprocess.split", "train, val, test fractions summing to 1", split)


def _check_data(values: dict[str, Any]) -> None:
    for key in ("batch_size",):
        if values[key] < 1:
            raise ConfigValueError(f"data.{key}", "an integer >= 1", values[key])
    if values["num_workers"] < 0:
        raise ConfigValueError("data.num_workers", "an integer >= 0", values["num_workers"])
    frame_rate = NOMINAL_FRAME_RATE_HZ.get(str(values.get("name")))
    rate = values["preprocess"]["sample_rate_hz"]
    if frame_rate is not None and rate > 0:
        ratio = frame_rate / rate
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigValueError(
                "data.preprocess.sample_rate_hz",
                f"a rate that divides {values['name']}'s frame rate of {frame_rate:g} Hz",
                rate,
                hint="e.g. " + ", ".join(f"{frame_rate / n:g}" for n in range(1, 6) if frame_rate / n >= 1),
            )


def _check_trainer(values: dict[str, Any]) -> None:
    every = values.get("checkpoint_every_n_steps")
    if every is not None and every < 1:
        raise ConfigValueError("trainer.checkpoint_every_n_steps", "a positive integer or null", every)
    epochs = values.get("max_epochs")
    if epochs is not None and epochs < -1:
        raise ConfigValueError("trainer.max_epochs", "an integer >= -1 (-1: no limit)", epochs)


def build_schemas() -> dict[str, type]:
    """The group -> schema dataclasses, generated from the signatures they configure."""
    from lightning.pytorch import Trainer

    from epn_lightning.data.config import GridConfig, PreprocessConfig
    from epn_lightning.data.datamodule import TrajectoryDataModule
    from epn_lightning.models.module import TrajectoryModule
    from epn_lightning.models.variants import NetConfig

    target = ("_target_", str, MISSING)
    net = _schema("NetSchema", _from_dataclass(NetConfig), {}, _check_net, "model.net.")
    model = _schema(
        "ModelSchema",
        _from_signature(TrajectoryModule.__init__),
        {"net": net},
        _check_model,
        "model.",
        extra=[target, ("_recursive_", bool, False)],
    )
    grid = _schema("GridSchema", _from_dataclass(GridConfig), {}, _check_grid, "data.preprocess.grid.")
    preprocess = _schema(
        "PreprocessSchema",
        _from_dataclass(PreprocessConfig),
        {"grid": grid},
        _check_preprocess,
        "data.preprocess.",
    )
    data = _schema(
        "DataSchema",
        _from_signature(TrajectoryDataModule.__init__),
        {"preprocess": preprocess},
        _check_data,
        "data.",
        extra=[target],
        untyped=("root",),  # a path, null, or a node that builds one (bundled_root)
    )
    trainer = _schema(
        "TrainerSchema",
        _from_signature(Trainer.__init__),
        {},
        _check_trainer,
        "trainer.",
        extra=[target, ("checkpoint_every_n_steps", Optional[int], None)],  # noqa: UP045 - OmegaConf
    )
    return {"model": model, "data": data, "trainer": trainer}


def register_schemas() -> None:
    """Store the schemas as `<group>/_schema` (idempotent)."""
    store = ConfigStore.instance()
    for group, schema in build_schemas().items():
        store.store(group=group, name=SCHEMA_NAME, node=schema)


def validate_config(cfg: DictConfig) -> None:
    """Check the values of the composed `model`, `data` and `trainer` groups (see the module
    docstring); a group without `_target_` (e.g. epn-eval's informative `model`) is skipped."""
    for group in ("model", "data", "trainer"):
        node = cfg.get(group)
        if isinstance(node, DictConfig) and "_target_" in node and OmegaConf.get_type(node) is not dict:
            OmegaConf.to_object(node)
