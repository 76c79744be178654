"""PNG figures: multimodal predictions (paper Fig. 3 style) and RMSE over horizon.

Figures are drawn on a bare `matplotlib.figure.Figure` (Agg canvas, no display, no pyplot
state) at a fixed size, and saved atomically.
"""

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Final

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from epn_lightning.atomic import atomic_write
from epn_lightning.data.relations import RELATION_NAMES

if TYPE_CHECKING:
    from epn_lightning.metrics.counterfactual import ShiftPoints

DPI: Final[int] = 100
PREDICTIONS_FIGSIZE_IN: Final[tuple[float, float]] = (12.0, 7.0)
PREDICTIONS_SIZE_PX: Final[tuple[int, int]] = (1200, 700)
"""(width, height) of `plot_predictions` PNGs."""
RMSE_FIGSIZE_IN: Final[tuple[float, float]] = (6.0, 4.0)
RMSE_SIZE_PX: Final[tuple[int, int]] = (600, 400)
"""(width, height) of `plot_rmse_over_horizon` PNGs."""
SHIFT_FIGSIZE_IN: Final[tuple[float, float]] = (6.0, 6.0)
SHIFT_SIZE_PX: Final[tuple[int, int]] = (600, 600)
"""(width, height) of `plot_counterfactual_shift` PNGs."""
_RELATION_COLOURS: Final[tuple[str, ...]] = ("tab:red", "tab:blue", "tab:orange", "tab:gray")
"""One colour per relation (RELATION_NAMES order: follower, leader, side, other)."""
_INTERVENTION_MARKERS: Final[tuple[str, ...]] = ("o", "v", "^", "<", ">", "s", "D")

_MODE_COLOURS: Final[tuple[str, ...]] = (
    "tab:blue",
    "tab:orange",
    "tab:purple",
    "tab:cyan",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "gold",
)
"""Prediction colours, distinct from history (black), ground truth (green) and plan (red)."""


@dataclass
class PredictionExample:
    """One panel: metres in the target-centred frame (x lateral, y longitudinal)."""

    title: str
    hist: np.ndarray  # (Th, 2) target history
    plan: np.ndarray  # (Tf, 2) ego's planned trajectory
    fut: np.ndarray  # (Tf, 2) target ground-truth future
    preds: np.ndarray  # (K, Tf, 2) predicted trajectories
    ego_hist: np.ndarray | None = None  # (Th, 2) ego history
    alt_plan: np.ndarray | None = None  # (Tf, 2) another ego plan (e.g. braking)
    alt_preds: np.ndarray | None = None  # (K, Tf, 2) predictions under alt_plan
    alt_label: str = "braking plan"
    rate_hz: float = 5.0  # sample rate: time axis of the lateral-offset panel


MIN_LATERAL_SPAN_M: Final[float] = 2.0
"""The lateral-offset panel shows at least this many metres, so centimetre wiggles look small."""


def mode_colours(k: int) -> list:
    """k distinct colours: the fixed palette, then evenly spaced turbo colours beyond it."""
    if k <= len(_MODE_COLOURS):
        return list(_MODE_COLOURS[:k])
    return [colormaps["turbo"](v) for v in np.linspace(0.05, 0.95, k)]


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    FigureCanvasAgg(fig)
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))


def _road(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2) x lateral, y longitudinal -> (horizontal, vertical) = (longitudinal, lateral)."""
    points = np.asarray(points, dtype=float)
    return points[..., 1], points[..., 0]


def _modes(preds: np.ndarray) -> np.ndarray:
    preds = np.asarray(preds, dtype=float)
    return preds[None] if preds.ndim == 2 else preds  # (K, Tf, 2)


def _road_panel(ax, sample: PredictionExample) -> None:
    preds = _modes(sample.preds)  # (K, Tf, 2)
    colours = mode_colours(preds.shape[0])
    for mode, colour in enumerate(colours):
        ax.plot(*_road(preds[mode]), color=colour, lw=1.2, label=f"prediction {mode + 1}")
    if sample.alt_preds is not None:
        for mode, colour in enumerate(colours):
            label = f"under the {sample.alt_label}" if mode == 0 else None
            ax.plot(*_road(_modes(sample.alt_preds)[mode]), color=colour, lw=1.2, ls=":", label=label)
    ax.plot(*_road(sample.hist), color="black", lw=2.0, marker=".", ms=3, label="target history")
    ax.plot(*_road(sample.fut), color="tab:green", lw=2.0, ls="--", label="ground truth")
    if sample.ego_hist is not None:
        ax.plot(*_road(sample.ego_hist), color="tab:gray", lw=2.0, marker=".", ms=3, label="ego history")
    ax.plot(*_road(sample.plan), color="tab:red", lw=2.0, ls="-.", label="ego plan")
    if sample.alt_plan is not None:
        ax.plot(*_road(sample.alt_plan), color="tab:red", lw=2.0, ls=":", label=f"ego {sample.alt_label}")
    ax.set_title(sample.title)
    ax.set_xlabel("longitudinal y (m)")
    ax.set_ylabel("lateral x (m)")
    ax.invert_yaxis()
    ax.grid(True, alpha=0.3)


def _lateral_panel(ax, sample: PredictionExample) -> None:
    """Lateral offset x over time (history t <= 0, future t > 0), at least MIN_LATERAL_SPAN_M tall."""
    hist, fut, preds = np.asarray(sample.hist, float), np.asarray(sample.fut, float), _modes(sample.preds)
    t_hist = np.arange(-hist.shape[0] + 1, 1) / sample.rate_hz  # (Th,)
    t_fut = np.arange(1, fut.shape[0] + 1) / sample.rate_hz  # (Tf,)
    colours = mode_colours(preds.shape[0])
    for mode, colour in enumerate(colours):
        ax.plot(t_fut, preds[mode, :, 0], color=colour, lw=1.2)
    if sample.alt_preds is not None:
        for mode, colour in enumerate(colours):
            ax.plot(t_fut, _modes(sample.alt_preds)[mode, :, 0], color=colour, lw=1.2, ls=":")
    ax.plot(t_hist, hist[:, 0], color="black", lw=2.0, marker=".", ms=3)
    ax.plot(t_fut, fut[:, 0], color="tab:green", lw=2.0, ls="--")
    values = np.concatenate([hist[:, 0], fut[:, 0], preds[..., 0].ravel()])
    low, high = float(values.min()), float(values.max())
    pad = max(0.0, MIN_LATERAL_SPAN_M - (high - low)) / 2 + 0.1
    ax.set_ylim(high + pad, low - pad)  # inverted: the driver's left upwards, as above
    ax.axvline(0.0, color="tab:gray", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("lateral offset x (m)")
    ax.grid(True, alpha=0.3)


def plot_predictions(path: str | os.PathLike, samples: Sequence[PredictionExample]) -> Path:
    """One column per example. Top: target history, ego history and plan, ground truth, all k
    predictions (and, if given, the predictions under another plan, dotted). Bottom: the lateral
    offset over time on a readable scale.

    Longitudinal distance runs to the right (direction of travel), lateral distance upwards
    towards the driver's left (the lateral axis is inverted, since x grows to the right).
    """
    if not samples:
        raise ValueError("plot_predictions needs at least one PredictionExample")
    fig = Figure(figsize=PREDICTIONS_FIGSIZE_IN, dpi=DPI, layout="constrained")
    axes = fig.subplots(2, len(samples), squeeze=False, height_ratios=(3, 2))
    for column, sample in enumerate(samples):
        _road_panel(axes[0, column], sample)
        _lateral_panel(axes[1, column], sample)
    handles: dict[str, object] = {}  # label -> first handle, over every panel
    for ax in axes[0]:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    labels = list(handles)
    fig.legend([handles[label] for label in labels], labels, loc="outside right upper", fontsize="x-small")
    return _save(fig, path)


def plot_rmse_over_horizon(
    path: str | os.PathLike, curves: Mapping[str, Sequence[float]], horizons_s: Sequence[float]
) -> Path:
    """One RMSE-over-horizon line per model; an empty `curves` gives labelled, empty axes."""
    fig = Figure(figsize=RMSE_FIGSIZE_IN, dpi=DPI, layout="constrained")
    ax = fig.subplots()
    for name, values in curves.items():
        if len(values) != len(horizons_s):
            raise ValueError(f"curve {name!r} has {len(values)} values for {len(horizons_s)} horizons")
        ax.plot(list(horizons_s), list(values), marker="o", label=name)
    ax.set_xlabel("prediction horizon (s)")
    ax.set_ylabel("RMSE (m)")
    ax.set_xticks(list(horizons_s))
    ax.grid(True, alpha=0.3)
    if curves:
        ax.legend(loc="upper left", fontsize="small")
    else:
        ax.text(0.5, 0.5, "no successful runs", ha="center", va="center", transform=ax.transAxes)
    return _save(fig, path)


def plot_counterfactual_shift(path: str | os.PathLike, points: "ShiftPoints", horizon: str = "5s") -> Path:
    """Predicted against true longitudinal shift (m) of each pair's position at `horizon`, one colour
    per relation, one marker per intervention, and the diagonal (a perfect prediction of the reaction)."""
    fig = Figure(figsize=SHIFT_FIGSIZE_IN, dpi=DPI, layout="constrained")
    ax = fig.subplots()
    kinds = list(dict.fromkeys(points.intervention))
    kind = np.asarray(points.intervention, dtype=object)
    for r, (name, colour) in enumerate(zip(RELATION_NAMES, _RELATION_COLOURS, strict=True)):
        for i, intervention in enumerate(kinds):
            hit = (points.relation == r) & (kind == intervention)
            if hit.any():
                marker = _INTERVENTION_MARKERS[i % len(_INTERVENTION_MARKERS)]
                x, y = points.true_m[hit], points.pred_m[hit]
                ax.scatter(x, y, s=14, color=colour, marker=marker, label=f"{name}, {intervention}")
    values = np.concatenate([points.true_m, points.pred_m, [0.0]])
    low, high = float(values.min()) - 0.5, float(values.max()) + 0.5
    ax.plot([low, high], [low, high], color="black", lw=0.8, ls="--", label="predicted = true")
    ax.set_xlim(low, high)
    ax.set_ylim(low, high)
    ax.set_xlabel(f"true longitudinal shift at {horizon} (m)")
    ax.set_ylabel(f"predicted longitudinal shift at {horizon} (m)")
    ax.set_title("counterfactual minus factual world")
    ax.grid(True, alpha=0.3)
    if not points.relation.size:
        ax.text(0.5, 0.5, "no paired samples", ha="center", va="center", transform=ax.transAxes)
    ax.legend(loc="best", fontsize="x-small")
    return _save(fig, path)
