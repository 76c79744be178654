"""scene.png of `epn-predict`: the road and vehicles at t, each plan and the targets' predicted
modes under it in the plan's own colour.

Drawn with travel (y) to the right and x (+ to the right of travel) downwards, so the picture
looks like a road seen from above. Lane lines are placed halfway between the lanes' mean
positions of the vehicles at t (no lane markings are read).
"""

from pathlib import Path
from typing import Final

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from epn_lightning.atomic import atomic_write
from epn_lightning.plans import LANE_WIDTH_M
from epn_lightning.predict import Prediction, Scene

SCENE_FIGSIZE_IN: Final[tuple[float, float]] = (14.0, 5.0)


def lane_lines(vehicles_x: np.ndarray, lanes: np.ndarray) -> tuple[list[float], tuple[float, float]]:
    """(dashed lines between adjacent lanes, (left edge, right edge)) in x, from the vehicles at t."""
    ids = np.unique(lanes)
    centres = np.array([vehicles_x[lanes == lane].mean() for lane in ids])  # (lanes,)
    centres.sort()
    inner = [float(v) for v in (centres[1:] + centres[:-1]) / 2.0]
    return inner, (float(centres[0] - LANE_WIDTH_M / 2), float(centres[-1] + LANE_WIDTH_M / 2))


def plot_scene(path: Path, scene: Scene, prediction: Prediction) -> Path:
    """Write the scene figure; returns path."""
    fig = Figure(figsize=SCENE_FIGSIZE_IN)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    vehicles = scene.vehicles
    inner, (left, right) = lane_lines(vehicles["x"].to_numpy(), vehicles["lane"].to_numpy())
    for x in inner:
        ax.axhline(x, color="0.6", linestyle="--", linewidth=0.8)
    for x in (left, right):
        ax.axhline(x, color="0.3", linewidth=1.2)
    targets = set(scene.target_ids)
    for row in vehicles.itertuples():
        vid = int(row.vehicle_id)
        face = "tab:red" if vid == scene.ego_id else ("0.25" if vid in targets else "0.75")
        ax.scatter([row.y], [row.x], marker="s", s=60, color=face, zorder=3)
        if vid in targets or vid == scene.ego_id:
            ax.annotate(str(vid), (row.y, row.x - 0.6), fontsize=7, ha="center", zorder=4)
    hist = scene.batch.hist.double() + scene.origin.unsqueeze(1)  # (U, Th, 2)
    for track in hist.numpy():
        ax.plot(track[:, 1], track[:, 0], color="black", linewidth=1.0)
    ego = scene.ego_hist.numpy()
    ax.plot(ego[:, 1], ego[:, 0], color="tab:red", linewidth=1.0)
    colours = colormaps["tab10"]
    traj = prediction.trajectories.numpy()  # (P, U, K, Tf, 2)
    for p, name in enumerate(prediction.plan_names):
        colour = colours(p % 10)
        plan = prediction.plans[p].numpy()
        ax.plot(plan[:, 1], plan[:, 0], color=colour, linewidth=2.5, label=f"plan {name}")
        for modes in traj[p]:
            for mode in modes:
                ax.plot(mode[:, 1], mode[:, 0], color=colour, linewidth=0.8, alpha=0.6)
    shown = np.concatenate([traj[..., 0].reshape(-1), prediction.plans[..., 0].numpy().reshape(-1)])
    ax.set_ylim(
        max(right, shown.max()) + 1.0, min(left, shown.min()) - 1.0
    )  # x (+ right of travel) downwards
    ax.set_xlabel("longitudinal y (m), travel to the right")
    ax.set_ylabel("lateral x (m)")
    ax.set_title(
        f"{scene.recording} frame {scene.frame}, ego {scene.ego_id} (red), {scene.num_targets} targets "
        f"(dark), {prediction.protocol} modes"
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))
