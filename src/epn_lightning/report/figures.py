"""PNG figures: multimodal predictions (paper Fig. 3 style) and RMSE over horizon.

Figures are drawn on a bare `matplotlib.figure.Figure` (Agg canvas, no display, no pyplot
state) at a fixed size, and saved atomically.
"""

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from epn_lightning.report.metrics_json import atomic_write

DPI: Final[int] = 100
PREDICTIONS_FIGSIZE_IN: Final[tuple[float, float]] = (12.0, 4.0)
PREDICTIONS_SIZE_PX: Final[tuple[int, int]] = (1200, 400)
"""(width, height) of `plot_predictions` PNGs."""
RMSE_FIGSIZE_IN: Final[tuple[float, float]] = (6.0, 4.0)
RMSE_SIZE_PX: Final[tuple[int, int]] = (600, 400)
"""(width, height) of `plot_rmse_over_horizon` PNGs."""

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


def plot_predictions(path: str | os.PathLike, samples: Sequence[PredictionExample]) -> Path:
    """One panel per example: target history, ego history and plan, ground truth, all k predictions.

    Longitudinal distance runs to the right (direction of travel), lateral distance upwards
    towards the driver's left (the lateral axis is inverted, since x grows to the right).
    """
    if not samples:
        raise ValueError("plot_predictions needs at least one PredictionExample")
    fig = Figure(figsize=PREDICTIONS_FIGSIZE_IN, dpi=DPI, layout="constrained")
    axes = fig.subplots(1, len(samples), squeeze=False)[0]
    for ax, sample in zip(axes, samples, strict=True):
        preds = np.asarray(sample.preds, dtype=float)  # (K, Tf, 2)
        if preds.ndim == 2:
            preds = preds[None]
        for mode, colour in enumerate(mode_colours(preds.shape[0])):
            ax.plot(*_road(preds[mode]), color=colour, lw=1.2, label=f"prediction {mode + 1}")
        ax.plot(*_road(sample.hist), color="black", lw=2.0, marker=".", ms=3, label="target history")
        ax.plot(*_road(sample.fut), color="tab:green", lw=2.0, ls="--", label="ground truth")
        if sample.ego_hist is not None:
            ax.plot(*_road(sample.ego_hist), color="tab:gray", lw=2.0, marker=".", ms=3, label="ego history")
        ax.plot(*_road(sample.plan), color="tab:red", lw=2.0, ls="-.", label="ego plan")
        ax.set_title(sample.title)
        ax.set_xlabel("longitudinal y (m)")
        ax.set_ylabel("lateral x (m)")
        ax.invert_yaxis()
        ax.grid(True, alpha=0.3)
    handles, labels = axes[-1].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right upper", fontsize="x-small")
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
