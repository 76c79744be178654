"""Names of the metrics, torch-free: protocol labels, horizon keys, breakdown groups and axes.

The torch metrics (selection, displacement, breakdown, counterfactual) import these, and so do
the reports, which read metrics.json without importing torch.
"""

from typing import Final, Literal

from epn_lightning.data.maneuvers import LATERAL_NAMES, LONGITUDINAL_NAMES
from epn_lightning.data.relations import RELATION_NAMES

Protocol = Literal["best_of_k", "most_likely"]
Rule = Literal["ade", "fde"]

PROTOCOLS: Final[dict[str, str]] = {
    "best_of_k": "oracle: per sample, the mode closest to the ground truth (lowest full-horizon ADE or FDE)",
    "most_likely": "the mode with the highest predicted probability",
    "unimodal": "the model predicts a single trajectory",
}
"""What each evaluation protocol means; best-of-k and most-likely numbers are not comparable."""

RULES: Final[tuple[str, ...]] = ("ade", "fde")

QUANTITIES: Final[tuple[str, ...]] = ("rmse", "ade", "fde")
"""Per-horizon quantities, each a {"1s": ..., "5s": ...} mapping in metrics.json."""

GROUPS: Final[tuple[str, ...]] = (
    "all",
    *(f"by_maneuver/{name}" for name in (*LATERAL_NAMES, *LONGITUDINAL_NAMES)),
    "by_maneuver/lane_change",
    *(f"by_relation/{name}" for name in RELATION_NAMES),
)
"""Sample groups, in the column order of `breakdown_groups`; lane_change = left or right."""

AXES: Final[tuple[str, ...]] = ("2d", "lateral", "longitudinal", "lateral_oracle")
"""Errors split per group: Euclidean, |dx|, |dy| of the selected trajectory; |dx| of the lateral best-of-k."""

LATERAL_ORACLE_LABEL: Final[str] = (
    "oracle: per sample, the mode with the lowest lateral ADE over the full horizon"
)

SHIFT_KEYS: Final[tuple[str, ...]] = ("true_shift_m", "pred_shift_m", "shift_rmse_m", "no_reaction_rmse_m")
"""Counterfactual shift values per group, without the axis prefix."""


def horizon_key(horizon_s: float) -> str:
    """Key of a horizon in metric names and metrics.json: 1 -> "1s", 0.5 -> "0.5s"."""
    return f"{horizon_s:g}s"


def protocol_label(protocol: str, k: int, rule: str | None = None) -> str:
    """Human-readable protocol, the one spelling used by tables and metrics.json.

    `k == 1` is "unimodal" whatever the protocol; best-of-k reads "best-of-6 (min ADE)".
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; expected one of {sorted(PROTOCOLS)}")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if k == 1 or protocol == "unimodal":
        return "unimodal"
    if protocol == "most_likely":
        return "most likely"
    if rule not in RULES:
        raise ValueError(f"best_of_k needs a selection rule in {RULES}, got {rule!r}")
    return f"best-of-{k} (min {rule.upper()})"
