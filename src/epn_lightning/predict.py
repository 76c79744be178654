"""Ask a trained model what the traffic will do if the ego follows plan P (no Hydra, no Trainer).

- `Scene`: one time step t of one recording as the model sees it: the samples the dataset builds
  for that (ego, frame) (same targets, grid, histories: data/samples.py and data/dataset.py),
  each target's position at t in the scene's frame, and the ego's state.
- `Predictor.predict(scene, plans)`: trajectories of every target under each of P candidate
  plans. The histories and the neighbour branch are encoded once per scene
  (`encode_targets`); only the plan encoder, the plan branch, the heads and the decoder run
  per plan, vectorised over plans x targets x modes. The CVAE's latent draws are made once per
  target (from `seed`) and shared by all plans, so the plans' predictions differ by the plan only.

The scene's frame is the recording's canonical frame (metres; x lateral, + to the right; y
along travel). Predictions come back in it, in float64.
"""

import json
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from epn_lightning.checkpoints import load_module
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.datamodule import as_preprocess_config, validate_preprocess
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.grid import grid_half_extent_m
from epn_lightning.data.kinematics import downsample_step
from epn_lightning.data.samples import build_arrays
from epn_lightning.data.schema import Recording, canonical_tracks
from epn_lightning.data.split import SPLIT_NAMES
from epn_lightning.errors import UserError
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models.encoder import TargetContext
from epn_lightning.models.heads import HeadInputs
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.plans import LANE_WIDTH_M, make_plan

TABLE_COLUMNS: tuple[str, ...] = ("vehicle_id", "frame", "x", "y", "speed", "accel", "lane")
"""Columns `Scene.from_tracks` needs (canonical frame and units, data/schema.py)."""
PREDICTION_COLUMNS: tuple[str, ...] = ("plan", "target_id", "mode", "prob", "step", "t_s", "x_m", "y_m")


class SceneError(UserError, ValueError):
    """A scene that cannot be built: unknown recording, frame or ego, or no targets. Its message
    is one sentence (`epn-predict: error: <message>`)."""

    def __init__(self, message: str, hint: str | None = None) -> None:
        self.where, self.expected, self.found, self.hint = "scene", message, None, hint
        Exception.__init__(self, message)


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


def _nearby(values: np.ndarray, wanted: int, count: int = 5) -> list[int]:
    """The `count` values closest to `wanted`, sorted."""
    values = np.unique(values)
    order = np.argsort(np.abs(values - wanted), kind="stable")[:count]
    return sorted(int(v) for v in values[order])


@dataclass(frozen=True)
class Scene:
    """One time step t of one recording: the U targets of one ego, as the dataset's samples."""

    batch: TrajectoryBatch  # U samples (one per target), target-relative metres, as TrajectoryDataset
    origin: Tensor  # (U, 2) float64 each target's position at t in the scene's frame
    recording: str
    frame: int  # raw frame number of t
    ego_id: int
    rate_hz: float  # sample rate of the histories and plans
    ego_hist: Tensor  # (Th, 2) float64 ego positions t-Th+1 .. t in the scene's frame
    ego_speed: float  # m/s at t
    ego_future: Tensor | None  # (Tf, 2) float64 the ego's recorded future, None if unknown
    vehicles: pd.DataFrame  # every vehicle at t: vehicle_id, x, y, lane (scene's frame)
    preprocess: PreprocessConfig
    split: str | None = None  # the targets' split when they share one (recorded scenes), else None

    @property
    def target_ids(self) -> list[int]:
        return [int(v) for v in self.batch.target_id]

    @property
    def num_targets(self) -> int:
        return self.batch.batch_size

    @property
    def future_steps(self) -> int:
        return int(self.batch.plan.shape[1])

    @classmethod
    def from_arrays(
        cls,
        arrays: dict[str, np.ndarray],
        recording: str,
        frame: int,
        ego: int,
        has_future: bool = True,
    ) -> "Scene":
        """The scene of (recording, frame, ego) in preprocessed arrays (data/samples.py): its
        samples gathered by TrajectoryDataset, as a dataloader would."""
        names = [str(n) for n in arrays["recording_names"]]
        if recording not in names:
            raise SceneError(f"unknown recording {recording!r}; the data has {names}")
        rec = names.index(recording)
        in_rec = arrays["row_recording"] == rec  # (R,)
        ego_rows = np.flatnonzero(in_rec & (arrays["row_vehicle"] == ego))
        if ego_rows.size == 0:
            ids = arrays["row_vehicle"][in_rec]
            raise SceneError(
                f"no vehicle {ego} in recording {recording!r} ({np.unique(ids).size} vehicles, ids "
                f"{int(ids.min())}..{int(ids.max())}); nearby ids: {_nearby(ids, ego)}"
            )
        frames = arrays["row_frame"][ego_rows]
        at = ego_rows[frames == frame]
        if at.size == 0:
            raise SceneError(
                f"ego {ego} of {recording!r} is observed at the sample rate in frames "
                f"{int(frames.min())}..{int(frames.max())} ({frames.size} steps), not in frame {frame}; "
                f"nearby frames: {_nearby(frames, frame)}"
            )
        ego_row = int(at[0])
        ids = np.flatnonzero(arrays["smp_ego"] == ego_row)
        if ids.size == 0:
            with_samples = np.unique(
                arrays["row_frame"][arrays["smp_ego"][np.isin(arrays["smp_ego"], ego_rows)]]
            )
            hint = (
                f"frames where it has targets: {int(with_samples.min())}..{int(with_samples.max())}, "
                f"nearby {_nearby(with_samples, frame)}"
                if with_samples.size
                else "it has targets in no frame"
            )
            raise SceneError(
                f"ego {ego} of {recording!r} has no targets at frame {frame} (a target needs its full "
                f"history and future inside the ego's area A_tar, the ego its full future); {hint}"
            )
        batch = TrajectoryDataset(arrays, "test", ids).__getitems__(list(range(ids.size)))
        pos = arrays["row_pos"].astype(np.float64)  # (R, 2)
        th, tf = batch.hist.shape[1], batch.fut.shape[1]
        start = int(arrays["row_track_start"][ego_row])
        hist_rows = np.maximum(np.arange(ego_row - th + 1, ego_row + 1), start)  # as the dataset's ego_hist
        at_t = np.flatnonzero(in_rec & (arrays["row_frame"] == frame))
        splits = np.unique(arrays["smp_split"][ids])
        settings = _settings(arrays)
        return cls(
            batch=batch,
            origin=torch.from_numpy(pos[arrays["smp_target"][ids]]),
            recording=recording,
            frame=int(frame),
            ego_id=int(ego),
            rate_hz=float(settings["sample_rate_hz"]),
            ego_hist=torch.from_numpy(pos[hist_rows]),
            ego_speed=float(arrays["row_speed"][ego_row]),
            ego_future=torch.from_numpy(pos[ego_row + 1 : ego_row + 1 + tf]) if has_future else None,
            vehicles=pd.DataFrame(
                {
                    "vehicle_id": arrays["row_vehicle"][at_t],
                    "x": pos[at_t, 0],
                    "y": pos[at_t, 1],
                    "lane": arrays["row_lane"][at_t].astype(np.int64),
                }
            ),
            preprocess=PreprocessConfig.from_dict(settings),
            split=SPLIT_NAMES[int(splits[0])] if has_future and splits.size == 1 else None,
        )

    @classmethod
    def from_recording(
        cls,
        recording: Recording,
        frame: int,
        ego: int,
        preprocess: PreprocessConfig | Mapping[str, Any] | None = None,
    ) -> "Scene":
        """The scene of (frame, ego) in a recording the readers produced, through build_arrays
        (the code that builds training samples) with `preprocess` (default: the paper's)."""
        cfg = validate_preprocess(as_preprocess_config(preprocess))  # type: ignore[arg-type]
        return cls.from_arrays(build_arrays([recording], cfg), recording.name, frame, ego)

    @classmethod
    def from_tracks(
        cls,
        table: pd.DataFrame,
        ego: int,
        frame: int | None = None,
        frame_rate: float | None = None,
        preprocess: PreprocessConfig | Mapping[str, Any] | None = None,
        name: str = "tracks",
    ) -> "Scene":
        """A scene from a plain table of tracks (TABLE_COLUMNS, canonical frame and units) at
        `frame` (default: the ego's last frame), `frame_rate` Hz (default: the sample rate).

        Rows after t are dropped and every vehicle observed at t is continued at constant
        velocity for T_f steps, only so that the sample rules (which need a future) select the
        targets; the scene has no recorded future (plan `recorded` is refused)."""
        cfg = validate_preprocess(as_preprocess_config(preprocess))  # type: ignore[arg-type]
        missing = [c for c in TABLE_COLUMNS if c not in table.columns]
        if missing:
            raise SceneError(f"track table lacks columns {missing}; needs {list(TABLE_COLUMNS)}")
        rate = float(frame_rate if frame_rate is not None else cfg.sample_rate_hz)
        step = downsample_step(rate, cfg.sample_rate_hz)
        tracks = table.sort_values(["vehicle_id", "frame"], kind="stable").reset_index(drop=True)
        ego_frames = tracks["frame"][tracks["vehicle_id"] == ego].to_numpy()
        if ego_frames.size == 0:
            ids = tracks["vehicle_id"].to_numpy()
            raise SceneError(f"no vehicle {ego} in the track table; nearby ids: {_nearby(ids, ego)}")
        t = int(ego_frames.max()) if frame is None else int(frame)
        if t not in set(ego_frames.tolist()) or t % step:
            usable = ego_frames[ego_frames % step == 0]
            raise SceneError(
                f"ego {ego} has no row at frame {t} on the sample grid (frames divisible by {step}); "
                f"its frames: {int(ego_frames.min())}..{int(ego_frames.max())}, nearby usable: "
                f"{_nearby(usable, t) if usable.size else []}"
            )
        past = tracks[tracks["frame"] <= t]
        future = _constant_velocity_rows(past, t, cfg.future_steps * step)
        full = pd.concat([past, future], ignore_index=True)
        for column, value in (("vclass", 2), ("length", 4.5), ("width", 1.8)):
            if column not in full.columns:
                full[column] = value
        recording = Recording(name=name, frame_rate=rate, tracks=canonical_tracks(full))
        arrays = build_arrays([recording], cfg)
        return cls.from_arrays(arrays, name, t, ego, has_future=False)


def _settings(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The preprocessing settings the arrays were built with."""
    return json.loads(str(arrays["preprocess_json"]))


def _constant_velocity_rows(past: pd.DataFrame, t: int, frames: int) -> pd.DataFrame:
    """For every vehicle with a row at frame t, `frames` rows t+1 .. t+frames at its last
    displacement per frame (extrapolation.py), speed, accel and lane held."""
    now = past[past["frame"] == t].set_index("vehicle_id")
    before = past[past["frame"] == t - 1].set_index("vehicle_id").reindex(now.index)
    prev = before[["x", "y"]].fillna(now[["x", "y"]]).to_numpy(dtype=np.float64)  # (V, 2)
    hist = torch.from_numpy(np.stack([prev, now[["x", "y"]].to_numpy(dtype=np.float64)], axis=1))  # (V, 2, 2)
    ahead = constant_velocity(hist, frames).numpy()  # (V, frames, 2)
    v = now.shape[0]
    rows = {
        "vehicle_id": np.repeat(now.index.to_numpy(), frames),
        "frame": np.tile(np.arange(t + 1, t + frames + 1), v),
        "x": ahead[..., 0].reshape(-1),
        "y": ahead[..., 1].reshape(-1),
    }
    for column in now.columns:
        if column not in rows and column != "frame":
            rows[column] = np.repeat(now[column].to_numpy(), frames)
    return pd.DataFrame(rows)


def tile_plans(batch: TrajectoryBatch, plans_rel: Tensor) -> TrajectoryBatch:
    """The P x U samples of `batch` (U) under plans_rel (P, U, Tf, 2): sample p * U + u is
    target u with plan p (the input of the ordinary batched forward)."""
    p, u = plans_rel.shape[:2]
    return replace(batch.repeat(p), plan=plans_rel.reshape(p * u, *plans_rel.shape[2:]))


def predict_tensors(
    module: TrajectoryModule, batch: TrajectoryBatch, plans_rel: Tensor, z: Tensor | None
) -> tuple[Tensor, Tensor | None]:
    """Tensor-level prediction: batch (U targets, metres), plans_rel (P, U, Tf, 2) relative to
    each target, z (U, K, L) latent samples (CVAE variants) -> pred (P, U, K, Tf, 2) in metres
    relative to each target, probs (P, U, K) or None."""
    p, u = plans_rel.shape[:2]
    if module.encoder is None:  # a rule without parameters: cheap, and it takes whole samples
        pred, probs = module(tile_plans(batch, plans_rel))  # (P*U, 1, Tf, 2)
        return pred.view(p, u, *pred.shape[1:]), None
    scale = module.net_config.position_scale_m
    scaled = module.scaled_batch(batch)
    context = module.encoder.encode_targets(scaled, distinct=True)  # rows (U,): one sample per target
    per_plan = TargetContext(context.social_nei, context.enc_dyn, context.row.repeat(p))  # row (P*U,)
    plan = plans_rel.reshape(p * u, *plans_rel.shape[2:]) / scale  # (P*U, Tf, 2)
    if module.prior_reads_plan:  # a plan-following prior: one per plan
        prior = module.trajectory_prior(scaled.repeat(p), plan)  # (P*U, 1, Tf, 2)
    else:
        prior = module.trajectory_prior(scaled).repeat(p, 1, 1, 1)  # (P*U, 1, Tf, 2)
    # through the module's encode_plan, so net.plan_conditioning, plan_frame, plan_fusion and plan_gain
    # apply as in training: enc (P*U, E) and the prior with the plan gain (P*U, 1, Tf, 2)
    ego_cell, ego_hist = scaled.ego_cell.repeat(p), scaled.ego_hist.repeat(p, 1, 1)
    enc, prior = module.encode_plan(per_plan, plan, ego_cell, prior, ego_hist)
    inputs = HeadInputs(enc=enc, prior=prior, scaled=scaled, batch=batch)  # batch: only rules read it
    pred, probs = module.head.predict(inputs, z=None if z is None else z.repeat(p, 1, 1))  # (P*U, K, Tf, 2)
    return pred.view(p, u, *pred.shape[1:]), None if probs is None else probs.view(p, u, -1)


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
        self, module: TrajectoryModule, device: str | torch.device | None = None, precision: str = "32-true"
    ) -> None:
        """`precision`: 32-true (float32; equals the ordinary forward to 1e-5) or bf16-mixed
        (bfloat16 autocast of the matrix products: faster on CPUs with AMX, not bit-equal)."""
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.module = module.to(self.device).eval()
        self.precision = precision

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, device: str | torch.device | None = None, precision: str = "32-true"
    ) -> "Predictor":
        return cls(load_module(Path(path), {}), device, precision)

    @property
    def future_steps(self) -> int:
        return int(self.module.hparams.future_steps)

    def check_scene(self, scene: Scene) -> None:
        """QueryError when the scene's data shape (T_h, T_f, rate, grid) is not the model's."""
        cfg = scene.preprocess
        try:
            self.module.check_compatible(
                history_steps=cfg.history_steps,
                future_steps=cfg.future_steps,
                sample_rate_hz=cfg.sample_rate_hz,
                grid_rows=cfg.grid.rows,
                grid_cols=cfg.grid.cols,
            )
        except ValueError as error:
            raise QueryError(
                "scene",
                "a scene of the data shape the model was trained on",
                found=str(error),
                hint="set data.preprocess as in the checkpoint's training run (its .hydra/config.yaml)",
            ) from None

    def latent_samples(
        self, num_targets: int, k: int | None = None, seed: int | None = None
    ) -> Tensor | None:
        """z (U, K, L) on the CPU, from `seed` (None: the global RNG), or None without a CVAE.
        With a seed the draws equal the ordinary forward's after torch.manual_seed(seed) on CPU."""
        module = self.module
        if not module.head.samples_endpoints:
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
        return module.head.latent_samples(num_targets, k, torch.empty(0), generator)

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
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16-mixed"):
            pred, probs = predict_tensors(
                self.module,
                scene.batch.to(self.device),
                rel.to(self.device),
                None if z is None else z.to(self.device),
            )  # (P, U, K, Tf, 2)
        trajectories = pred.float().cpu().double() + scene.origin.view(1, -1, 1, 1, 2)  # (P, U, K, Tf, 2)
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
            probs=None if probs is None else probs.float().cpu(),
            target_ids=scene.target_ids,
            plan_names=names,
            plans=plans64,
            protocol=self.module.protocol,
            rate_hz=scene.rate_hz,
        )


def pick_scene(
    arrays: dict[str, np.ndarray], split: str = "test", recording: str | None = None
) -> tuple[str, int, int]:
    """(recording, frame, ego) of the scene with the most targets, all of them in `split`
    (if no scene has only such targets: the most targets in `split`), in `recording` if given;
    ties go to the first ego row, so the choice is deterministic."""
    if split not in SPLIT_NAMES:
        raise ValueError(f"split must be one of {SPLIT_NAMES}, got {split!r}")
    ego = arrays["smp_ego"].astype(np.int64)  # (S,)
    in_split = arrays["smp_split"] == SPLIT_NAMES.index(split)  # (S,)
    if recording is not None:
        names = [str(n) for n in arrays["recording_names"]]
        if recording not in names:
            raise SceneError(f"unknown recording {recording!r}; the data has {names}")
        in_split &= arrays["row_recording"][ego] == names.index(recording)
    if not in_split.any():
        raise SceneError(
            f"the data has no {split}-split samples" + (f" in {recording!r}" if recording else "")
        )
    rows, inverse, total = np.unique(ego, return_inverse=True, return_counts=True)
    wanted = np.bincount(inverse, weights=in_split, minlength=rows.size)  # (E,) split samples per ego row
    score = np.where(wanted == total, wanted, 0.0)
    if score.max() == 0:
        score = wanted
    row = int(rows[int(np.argmax(score))])
    name = str(arrays["recording_names"][int(arrays["row_recording"][row])])
    return name, int(arrays["row_frame"][row]), int(arrays["row_vehicle"][row])
