"""Scenes: one time step t of one recording as the model sees it (`Scene`), built from
preprocessed arrays, a recording the readers produced, or a plain table of tracks; and the
choice of a scene in a split (`pick_scene`)."""

import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import Tensor

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.datamodule import as_preprocess_config, validate_preprocess
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.kinematics import downsample_step
from epn_lightning.data.samples import build_arrays
from epn_lightning.data.schema import Recording, canonical_tracks
from epn_lightning.data.split import SPLIT_NAMES
from epn_lightning.errors import UserError
from epn_lightning.extrapolation import constant_velocity

TABLE_COLUMNS: tuple[str, ...] = ("vehicle_id", "frame", "x", "y", "speed", "accel", "lane")
"""Columns `Scene.from_tracks` needs (canonical frame and units, data/schema.py)."""


class SceneError(UserError, ValueError):
    """A scene that cannot be built: unknown recording, frame or ego, or no targets. Its message
    is one sentence (`epn-predict: error: <message>`)."""

    def __init__(self, message: str, hint: str | None = None) -> None:
        self.where, self.expected, self.found, self.hint = "scene", message, None, hint
        Exception.__init__(self, message)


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
