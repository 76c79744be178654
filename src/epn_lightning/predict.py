"""Ask a trained model what the traffic will do if the ego follows plan P (no Hydra, no Trainer).

- `Scene` (scene.py): one time step t of one recording as the model sees it.
- `Predictor.predict(scene, plans)`: trajectories of every target under each of P candidate
  plans, through the model's own two steps (models/net.py): `encode` once per scene (histories,
  neighbours), `predict` under all plans at once, vectorised over plans x targets x modes. The
  CVAE's latent draws are made once per target (from `seed`) and shared by all plans, so the
  plans' predictions differ by the plan only.

The scene's frame is the recording's canonical frame (metres; x lateral, + to the right; y
along travel). Predictions come back in it, in float64.
"""

import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from epn_lightning.checkpoints import load_module
from epn_lightning.data.grid import grid_half_extent_m
from epn_lightning.errors import UserError
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.models.settings import shape_differences
from epn_lightning.plans import LANE_WIDTH_M, make_plan
from epn_lightning.scene import TABLE_COLUMNS, Scene, SceneError, pick_scene

__all__ = [
    "PREDICTION_COLUMNS",
    "TABLE_COLUMNS",
    "Prediction",
    "Predictor",
    "QueryError",
    "Scene",
    "SceneError",
    "pick_scene",
    "scene_plans",
]

PREDICTION_COLUMNS: tuple[str, ...] = ("plan", "target_id", "mode", "prob", "step", "t_s", "x_m", "y_m")


class QueryError(UserError, ValueError):
    """A plan query the model cannot answer: plans, plan names, k, the scene's data shape, or a
    size beyond the memory it would need. `where` names the setting (`plans`, `k`, `scene`)."""


MAX_K = 1000
"""The most latent samples per target `Predictor.predict` draws (the paper uses k = 6)."""
BYTES_PER_PREDICTED_STEP = 512
"""Memory a query needs per predicted point (plan x target x mode x step), an upper estimate:
the network's activations, the float64 trajectories, predictions.csv's table and text."""
MEMORY_FRACTION = 0.5
"""A query may use at most this fraction of the available memory (`check_query_size`)."""


def available_memory_bytes() -> int:
    """MemAvailable of /proc/meminfo, else the physical memory (bytes)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def check_query_size(
    plans: int, targets: int, k: int, future_steps: int, available: int | None = None
) -> int:
    """The bytes a query of P plans x U targets x k modes x T_f steps needs (estimate); a
    QueryError when that exceeds MEMORY_FRACTION of `available` (default: the memory free now)."""
    needed = plans * targets * k * future_steps * BYTES_PER_PREDICTED_STEP
    budget = int(MEMORY_FRACTION * (available_memory_bytes() if available is None else available))
    if needed > budget:
        rows = plans * targets * k
        largest = max(1, budget // (targets * k * future_steps * BYTES_PER_PREDICTED_STEP))
        raise QueryError(
            "plans",
            f"a query that fits in memory ({budget / 2**30:.2f} GiB, half of the memory available)",
            found=f"{plans} plans x {targets} targets x k={k} = {rows} trajectories, about "
            f"{needed / 2**30:.2f} GiB",
            hint=f"ask for fewer plans (at most {largest} at k={k}) or a smaller k",
        )
    return needed


@dataclass(frozen=True)
class Prediction:
    """What `Predictor.predict` returns; trajectories in the scene's frame."""

    trajectories: Tensor  # (P, U, K, Tf, 2) float64 scene frame
    probs: Tensor | None  # (P, U, K) mode probabilities (manoeuvre variants), None otherwise
    target_ids: list[int]  # (U,)
    plan_names: list[str]  # (P,)
    plans: Tensor  # (P, Tf, 2) float64 scene frame
    protocol: str  # how the modes are to be read: best_of_k, most_likely or unimodal
    rate_hz: float

    def to_frame(self) -> pd.DataFrame:
        """One row per (plan, target, mode, step): PREDICTION_COLUMNS; prob NaN without probs."""
        p, u, k, tf, _ = self.trajectories.shape
        grid = np.indices((p, u, k, tf)).reshape(4, -1)  # (4, P*U*K*Tf)
        points = self.trajectories.detach().cpu().numpy().reshape(-1, 2)
        probs = (
            np.full(p * u * k, np.nan)
            if self.probs is None
            else self.probs.detach().cpu().double().numpy().reshape(-1)
        )
        return pd.DataFrame(
            {
                "plan": np.asarray(self.plan_names, dtype=object)[grid[0]],
                "target_id": np.asarray(self.target_ids, dtype=np.int64)[grid[1]],
                "mode": grid[2],
                "prob": np.repeat(probs, tf),
                "step": grid[3] + 1,
                "t_s": (grid[3] + 1) / self.rate_hz,
                "x_m": points[:, 0],
                "y_m": points[:, 1],
            }
        )


def scene_plans(
    scene: Scene, names: Sequence[str], lane_width: float = LANE_WIDTH_M
) -> dict[str, np.ndarray]:
    """The named plan rules (plans.py) from the scene's ego state: name -> (Tf, 2) scene frame."""
    future = None if scene.ego_future is None else scene.ego_future.unsqueeze(0)
    speed = torch.tensor([scene.ego_speed], dtype=torch.float64)
    out = {}
    for name in names:
        plan = make_plan(
            name, scene.ego_hist.unsqueeze(0), speed, scene.future_steps, scene.rate_hz, future, lane_width
        )
        out[name] = plan[0].numpy()
    return out


def warn_plans_leaving(scene: Scene, plans: Tensor, names: Sequence[str]) -> list[str]:
    """Warn (and return the messages) where a plan (P, Tf, 2) leaves the road (laterally beyond
    the outermost vehicles at t by more than half a lane) or every target's grid A_nei (around
    the targets' constant-velocity extrapolations). Such plans are allowed."""
    messages = []
    x = scene.vehicles["x"].to_numpy()
    low, high = float(x.min()) - LANE_WIDTH_M / 2, float(x.max()) + LANE_WIDTH_M / 2
    half_length, half_width = grid_half_extent_m(scene.preprocess.grid)
    targets = constant_velocity(scene.batch.hist.double(), scene.future_steps) + scene.origin.unsqueeze(1)
    offset = plans.unsqueeze(1) - targets.unsqueeze(0)  # (P, U, Tf, 2)
    inside = (offset[..., 0].abs() <= half_width) & (offset[..., 1].abs() <= half_length)  # (P, U, Tf)
    for index, name in enumerate(names):
        lateral = plans[index, :, 0]
        off_road = torch.nonzero((lateral < low) | (lateral > high)).flatten()
        if off_road.numel():
            messages.append(
                f"plan {name!r} leaves the road (x outside {low:.1f}..{high:.1f} m) "
                f"from step {int(off_road[0]) + 1}"
            )
        outside = torch.nonzero(~inside[index].any(dim=0)).flatten()
        if outside.numel():
            messages.append(f"plan {name!r} is outside every target's grid from step {int(outside[0]) + 1}")
    for message in messages:
        warnings.warn(message, stacklevel=4)  # the caller of Predictor.predict (under no_grad)
    return messages


PRECISIONS: tuple[str, ...] = ("32-true", "bf16-mixed")
"""What `Predictor(precision=...)` accepts (Lightning's names)."""


class Predictor:
    """A trained model (any EPN-family variant or a baseline) answering plan queries on scenes."""

    def __init__(
        self,
        module: TrajectoryModule,
        device: str | torch.device | None = None,
        precision: str = "32-true",
        compile: bool | None = None,
    ) -> None:
        """`precision`: 32-true (float32; equals the ordinary forward to 1e-5) or bf16-mixed
        (bfloat16 autocast of the matrix products: faster on CPUs with AMX, not bit-equal).
        `compile`: set the module's model.compile (`TrajectoryModule.set_compiled`; float32
        only); None keeps it as trained."""
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.module = module.to(self.device).eval()
        if compile is not None:
            self.module.set_compiled(compile)
        self.precision = precision

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        device: str | torch.device | None = None,
        precision: str = "32-true",
        compile: bool | None = None,
    ) -> "Predictor":
        return cls(load_module(Path(path), {}), device, precision, compile)

    @property
    def future_steps(self) -> int:
        return int(self.module.hparams.future_steps)

    def check_scene(self, scene: Scene) -> None:
        """QueryError when the scene's data shape (T_h, T_f, rate, grid) is not the model's."""
        cfg = scene.preprocess
        shape = {
            "history_steps": cfg.history_steps,
            "future_steps": cfg.future_steps,
            "sample_rate_hz": cfg.sample_rate_hz,
            "grid_rows": cfg.grid.rows,
            "grid_cols": cfg.grid.cols,
        }
        differences = shape_differences(self.module.hparams, shape, ours="model", theirs="scene")
        if differences:
            raise QueryError(
                "scene",
                "a scene of the data shape the model was trained on",
                found=f"model variant {self.module.variant!r} was built for other data "
                f"({', '.join(differences)})",
                hint="set data.preprocess as in the checkpoint's training run (its .hydra/config.yaml)",
            )

    def latent_samples(
        self, num_targets: int, k: int | None = None, seed: int | None = None
    ) -> Tensor | None:
        """z (U, K, L) on the CPU, from `seed` (None: the global RNG), or None without a CVAE.
        With a seed the draws equal the ordinary forward's after torch.manual_seed(seed) on CPU."""
        module = self.module
        head = module.network.head
        if not head.samples_endpoints:
            if k is not None:
                raise QueryError(
                    "k",
                    f"null: only the CVAE (EPN) variants sample endpoints, not {module.variant!r}",
                    str(k),
                )
            return None
        if k is not None and (isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_K):
            raise QueryError("k", f"null or an integer in 1..{MAX_K} (latent samples per target)", repr(k))
        generator = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        return head.latent_samples(num_targets, k, torch.empty(0), generator)

    @torch.no_grad()
    def predict(
        self,
        scene: Scene,
        plans: Tensor | np.ndarray | Mapping[str, Any],
        k: int | None = None,
        seed: int | None = None,
        names: Sequence[str] | None = None,
    ) -> Prediction:
        """Every target's trajectories under each plan: plans (P, Tf, 2) in the scene's frame
        (or a mapping name -> (Tf, 2)); k latent samples (CVAE variants), reproducible from seed."""
        self.check_scene(scene)
        if isinstance(plans, Mapping):
            names = list(plans) if names is None else list(names)
            plans = (
                np.stack([np.asarray(v, dtype=np.float64) for v in plans.values()]) if plans else np.zeros(0)
            )
        plans64 = torch.as_tensor(np.asarray(plans, dtype=np.float64))  # (P, Tf, 2)
        tf = self.future_steps
        if plans64.dim() != 3 or plans64.shape[1:] != (tf, 2) or plans64.shape[0] < 1:
            raise QueryError(
                "plans", f"plans must be (P, {tf}, 2) with P >= 1 (T_f = {tf})", str(tuple(plans64.shape))
            )
        if not torch.isfinite(plans64).all():
            raise QueryError("plans", "finite positions", "NaN or infinite positions")
        names = [f"plan_{i}" for i in range(plans64.shape[0])] if names is None else [str(n) for n in names]
        if len(names) != plans64.shape[0]:
            raise QueryError("plans", f"one name per plan ({plans64.shape[0]})", f"{len(names)} names")
        empty = [i for i, name in enumerate(names) if not name.strip()]
        if empty:
            raise QueryError("plans", "a non-empty name for each plan", f"an empty name for plan {empty[0]}")
        if len(set(names)) != len(names):
            twice = sorted({n for n in names if names.count(n) > 1})
            raise QueryError("plans", "distinct plan names", f"{twice} more than once")
        rel64 = plans64.unsqueeze(1) - scene.origin.view(1, -1, 1, 2)  # (P, U, Tf, 2)
        for values, what in ((plans64, "position"), (rel64, "offset from a target")):
            bad = torch.nonzero(~torch.isfinite(values.float())).tolist()  # the dtype the model computes in
            if bad:
                index = bad[0]
                axis = "x_m" if index[-1] == 0 else "y_m"
                value = float(values[tuple(index)])
                raise QueryError(
                    "plans",
                    f"every {what} finite in float32 (|x| <= {torch.finfo(torch.float32).max:.3g} m)",
                    f"{value:.6g} in plan {names[index[0]]!r}, step {index[-2] + 1}, {axis}",
                )
        z = self.latent_samples(scene.num_targets, k, seed)  # (U, K, L): k is checked here
        check_query_size(plans64.shape[0], scene.num_targets, 1 if z is None else int(z.shape[1]), tf)
        warn_plans_leaving(scene, plans64, names)
        rel = rel64.float()  # (P, U, Tf, 2)
        network = self.module.network
        bf16 = self.precision == "bf16-mixed"
        # inference mode: no version counters or autograd bookkeeping per operator (call-bound at few targets)
        with torch.inference_mode(), torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=bf16):
            context = network.encode(scene.batch.to(self.device), distinct=True)  # one row per target
            pred, probs = network.predict(
                context, rel.to(self.device), None if z is None else z.to(self.device), distinct_plans=True
            )  # (P, U, K, Tf, 2) metres relative to each target, (P, U, K) or None
        # new tensors made outside inference mode are ordinary ones, which a caller may write to
        trajectories = pred.float().cpu().double() + scene.origin.view(1, -1, 1, 1, 2)  # (P, U, K, Tf, 2)
        probs = None if probs is None else probs.float().cpu().clone()
        if not torch.isfinite(trajectories).all():
            plan = int(torch.nonzero(~torch.isfinite(trajectories))[0, 0])
            raise QueryError(
                "plans",
                "a plan the model predicts finite trajectories for",
                f"NaN or infinite predictions under plan {names[plan]!r}",
                hint="a plan far from every target (thousands of metres) is outside what the model saw",
            )
        return Prediction(
            trajectories=trajectories,
            probs=probs,
            target_ids=scene.target_ids,
            plan_names=names,
            plans=plans64,
            protocol=self.module.protocol,
            rate_hz=scene.rate_hz,
        )
