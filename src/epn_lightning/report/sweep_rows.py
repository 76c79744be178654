"""The jobs of a sweep (`SweepRow`) and the paper's names and order of the variants they ran."""

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

from epn_lightning import units
from epn_lightning.metrics.names import horizon_key
from epn_lightning.models.variants import VARIANTS as MODEL_VARIANTS

VARIANTS: Final[tuple[tuple[str, str], ...]] = tuple(
    (key, spec.label) for key, spec in MODEL_VARIANTS.items()
)
"""Table 4 rows in paper order (ablation variants, then baselines): config key -> label."""

_ALIASES: Final[dict[str, str]] = {
    "cv": "constant_velocity",
    "constvel": "constant_velocity",
    "epnnp": "epn_no_plan",
    "epnwithoutplan": "epn_no_plan",
    "epnnoego": "epn_no_plan",
}


def _squash(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


_BY_SQUASHED: Final[dict[str, str]] = {
    **{_squash(key): key for key, _ in VARIANTS},
    **{_squash(label): key for key, label in VARIANTS},
    **_ALIASES,
}


def canonical_variant(variant: str) -> str | None:
    """The VARIANTS key of a variant spelled as key or label ("EPN (R)", "epn-r" -> "epn_r")."""
    return _BY_SQUASHED.get(_squash(variant))


def variant_label(variant: str) -> str:
    """Paper label of a variant; unknown variants keep their own name."""
    key = canonical_variant(variant)
    return dict(VARIANTS)[key] if key else variant


def setting_label(variant: str, setting: str = "") -> str:
    """Paper label of a variant, followed by the sweep's other overrides of that job, if any."""
    label = variant_label(variant)
    return f"{label} ({setting})" if setting else label


def variant_rank(variant: str) -> int:
    """Position in paper order; unknown variants sort after every known one."""
    key = canonical_variant(variant)
    keys = [k for k, _ in VARIANTS]
    return keys.index(key) if key else len(keys)


@dataclass
class SweepRow:
    """One job of a sweep: its metrics.json payload when it succeeded, the reason when it failed."""

    variant: str
    label: str
    status: Literal["ok", "failed", "running"]
    metrics: dict[str, Any] | None
    error: str | None
    job_dir: Path
    seed: int | None = None  # the job's `seed` when its config names one
    setting: str = ""  # the job's overrides that vary across the sweep, other than model and seed


def _horizons(metrics: dict[str, Any]) -> list[str]:
    return list(metrics["rmse"].keys())


def sort_rows(rows: Sequence[SweepRow]) -> list[SweepRow]:
    """Paper order; rows of the same or unknown variant keep their given order."""
    return sorted(rows, key=lambda row: variant_rank(row.variant))


def _ok(rows: Sequence[SweepRow]) -> list[SweepRow]:
    return [row for row in rows if row.status == "ok" and row.metrics is not None]


def _sweep_horizons(rows: Sequence[SweepRow]) -> list[str]:
    ok = _ok(rows)
    return _horizons(ok[0].metrics) if ok else [horizon_key(h) for h in units.HORIZONS_S]


def _datasets(rows: Sequence[SweepRow]) -> str:
    names = sorted({str(row.metrics.get("dataset", "?")) for row in _ok(rows)})
    return ", ".join(names) if names else "?"
