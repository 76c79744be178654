"""metrics.json of an evaluation (schema in docs/design.md): build, atomic write, checked read."""

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from epn_lightning.atomic import atomic_write_text
from epn_lightning.metrics.names import QUANTITIES, horizon_key, protocol_label
from epn_lightning.report.breakdown import breakdown_block

REQUIRED_KEYS: tuple[str, ...] = ("protocol", "k", *QUANTITIES, "miss_rate", "samples")


class MetricsFileError(ValueError):
    """A metrics.json that cannot be read or lacks a key; the message names the file."""


_HORIZON_KEY = re.compile(r"rmse_(\d+(?:\.\d+)?)s")


def _flatten(values: Mapping[str, Any], prefix: str | None) -> dict[str, Any]:
    """Metric names without their logging prefix ("test/rmse_1s" -> "rmse_1s").

    With `prefix`, only keys starting with it are kept; without, the leading "<stage>/" is
    stripped and two keys that strip to the same name are an error.
    """
    if prefix is not None:
        return {key[len(prefix) :]: value for key, value in values.items() if key.startswith(prefix)}
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = key.split("/", 1)[1] if "/" in key else key  # "test/breakdown/all/..." keeps its path
        if name in flat:
            raise ValueError(f"metric values hold {name!r} under two prefixes; pass prefix= to choose one")
        flat[name] = value
    return flat


def _present_horizons(flat: Mapping[str, Any]) -> list[float]:
    found = [float(m.group(1)) for m in map(_HORIZON_KEY.fullmatch, flat) if m]
    return sorted(found)


def build_metrics_json(
    values: Mapping[str, Any],
    protocol: str,
    k: int,
    rule: str | None,
    model: str,
    dataset: str,
    horizons_s: Sequence[float] | None = None,
    prefix: str | None = None,
    plan: str = "recorded",
) -> dict[str, Any]:
    """The metrics.json payload from flat metric values (`rmse_1s`, `test/ade_3s`, ... tensors or floats).

    `horizons_s=None` takes every horizon that has an `rmse_<h>s` value (a model with a shorter
    future has fewer); `prefix` (e.g. "test/") selects one stage's keys.
    """
    flat = _flatten(values, prefix)
    horizons = list(horizons_s) if horizons_s is not None else _present_horizons(flat)
    if not horizons:
        raise KeyError(f"metric values hold no horizon (no rmse_<h>s key); got {sorted(values)}")
    wanted = [f"{q}_{horizon_key(h)}" for q in QUANTITIES for h in horizons] + ["miss_rate", "samples"]
    missing = [key for key in wanted if key not in flat]
    if missing:
        raise KeyError(f"metric values lack {missing}; got {sorted(values)}")
    payload: dict[str, Any] = {
        "protocol": protocol_label(protocol, k, rule),
        "k": int(k),
        "selection": rule if protocol == "best_of_k" and k > 1 else None,
        "model": model,
        "dataset": dataset,
        "plan": plan,
    }
    for quantity in QUANTITIES:
        payload[quantity] = {horizon_key(h): float(flat[f"{quantity}_{horizon_key(h)}"]) for h in horizons}
    payload["miss_rate"] = float(flat["miss_rate"])
    if "endpoint_spread" in flat:  # optional: RMS spread (m) of the k endpoints, a collapse check
        payload["endpoint_spread"] = float(flat["endpoint_spread"])
    payload["samples"] = int(flat["samples"])
    breakdown = breakdown_block(flat, [horizon_key(h) for h in horizons])
    if breakdown is not None:  # optional: per axis, manoeuvre class and relation to the ego
        payload["breakdown"] = breakdown
    shifts = {
        tuple(key.split("/")[1:3]): value for key, value in flat.items() if key.startswith("plan_shift/")
    }
    if shifts:  # a non-recorded plan: mean longitudinal endpoint shift against the recorded plan
        payload["plan_shift"] = {}
        for (relation, name), value in shifts.items():
            number = float(value)
            payload["plan_shift"].setdefault(relation, {})[name] = None if math.isnan(number) else number
    return payload


def write_metrics_json(path: str | os.PathLike, payload: Mapping[str, Any]) -> Path:
    """Write `payload` as indented JSON, atomically (temporary file + os.replace)."""
    return atomic_write_text(path, json.dumps(dict(payload), indent=2) + "\n")


def read_metrics_json(path: str | os.PathLike) -> dict[str, Any]:
    """Read and check a metrics.json; MetricsFileError names the file and the bad or missing key."""
    path = Path(path)
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise MetricsFileError(f"{path}: cannot read metrics file ({err.strerror})") from err
    except json.JSONDecodeError as err:
        raise MetricsFileError(f"{path}: not valid JSON (line {err.lineno}, column {err.colno})") from err
    if not isinstance(payload, dict):
        raise MetricsFileError(f"{path}: expected a JSON object, found {type(payload).__name__}")
    for key in REQUIRED_KEYS:
        if key not in payload:
            raise MetricsFileError(f"{path}: missing key '{key}'")
    horizons = payload["rmse"].keys() if isinstance(payload["rmse"], dict) else ()
    if not horizons:
        raise MetricsFileError(f"{path}: key 'rmse' must map horizons like '1s' to numbers")
    for quantity in QUANTITIES:
        table = payload[quantity]
        if not isinstance(table, dict):
            raise MetricsFileError(f"{path}: key '{quantity}' must map horizons to numbers")
        for horizon in horizons:
            if horizon not in table:
                raise MetricsFileError(f"{path}: missing key '{quantity}.{horizon}'")
            if not isinstance(table[horizon], int | float):
                raise MetricsFileError(f"{path}: key '{quantity}.{horizon}' must be a number")
    return payload
