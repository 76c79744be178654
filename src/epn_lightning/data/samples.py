"""Sample index arrays: (target, ego) pairs, neighbour grids, labels and split (paper §III, §V-A).

Storage is flat and row-based. All recordings' rows at the sample rate are concatenated, sorted
by (recording, vehicle track, frame), so consecutive steps of one track are consecutive rows:
the history of row r is rows r-Th+1 .. r (valid while >= track_start[r]) and its future rows
r+1 .. r+Tf (valid while <= track_end[r]). A vehicle whose downsampled frames have a gap is
split into separate tracks there.

Arrays (R rows, M neighbour entries, S samples):
  row_pos (R, 2) float32 [x, y]; row_speed, row_accel (R,) float32; row_lane (R,) int16;
  row_vehicle, row_frame (R,) int64; row_recording (R,) int16; row_track_start, row_track_end
  (R,) int64 (first / last row of the row's track);
  nbr_ptr (R+1,) int64, nbr_row (M,) int32, nbr_cell (M,) int16: CSR of the neighbours of each
  row (only rows that are some sample's target have any): every vehicle at the same time inside
  the row's grid A_nei except itself, one per cell (the nearest), centre cell empty;
  smp_target, smp_ego (S,) int32 rows at t; smp_ego_cell (S,) int16; smp_lat, smp_lon,
  smp_relation (the target's relation to the ego, data/relations.py), smp_split (S,) int8;
  recording_names (n_rec,) str; preprocess_json () str.
"""

import json
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from epn_lightning.data.cache import CorruptCacheError
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.dataset import expand_csr
from epn_lightning.data.grid import grid_cells, grid_half_extent_m
from epn_lightning.data.kinematics import downsample_step, downsampled_rows, segment_bounds
from epn_lightning.data.maneuvers import MANEUVER_NAMES, lateral_labels, longitudinal_labels, maneuver_class
from epn_lightning.data.relations import RELATION_NAMES, ego_relations
from epn_lightning.data.schema import Recording
from epn_lightning.data.split import SPLIT_NAMES, time_split, vehicle_split

ROW_KEYS: tuple[str, ...] = (
    "row_pos",
    "row_speed",
    "row_accel",
    "row_lane",
    "row_vehicle",
    "row_frame",
    "row_recording",
    "row_track_start",
    "row_track_end",
)
SAMPLE_KEYS: tuple[str, ...] = (
    "smp_target",
    "smp_ego",
    "smp_ego_cell",
    "smp_lat",
    "smp_lon",
    "smp_relation",
    "smp_split",
)
SAMPLE_FORMAT: str = "samples-v2"
"""Names what a sample holds (v2: smp_relation; batches carry the ego's history); part of the
cache key, so a change of sample content never reuses an older cache."""
TARGET_AHEAD, TARGET_BEHIND, TARGET_LEFT, TARGET_RIGHT = 0, 1, 2, 3


def pairs_within(
    time: np.ndarray, x: np.ndarray, y: np.ndarray, half_length: float, half_width: float
) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (i, j), i != j, of rows at the same `time` with |dy| <= half_length
    and |dx| <= half_width; (P,) int64 each. Uses one sort and two searchsorted calls."""
    n = time.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.lexsort((y, time))
    ts, ys = time[order], y[order]
    span = float(ys.max() - ys.min()) + 2.0 * half_length + 1.0
    key = (ts - ts.min()).astype(np.float64) * span + (ys - ys.min())
    lo = np.searchsorted(key, key - half_length, side="left")
    hi = np.searchsorted(key, key + half_length, side="right")
    counts = hi - lo
    total = int(counts.sum())
    first = np.repeat(np.arange(n), counts)
    within = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    i, j = order[first], order[np.repeat(lo, counts) + within]
    keep = (i != j) & (np.abs(x[j] - x[i]) <= half_width) & (np.abs(y[j] - y[i]) <= half_length)
    return i[keep], j[keep]


def group_rank(keys: Sequence[np.ndarray], distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Order sorting by (*keys, distance) and each element's 0-based rank within its key group."""
    order = np.lexsort((distance, *reversed(keys)))
    n = order.shape[0]
    if n == 0:
        return order, np.zeros(0, np.int64)
    new = np.zeros(n, dtype=bool)
    new[0] = True
    for k in keys:
        ks = k[order]
        new[1:] |= ks[1:] != ks[:-1]
    group_start = np.maximum.accumulate(np.where(new, np.arange(n), 0))
    return order, np.arange(n) - group_start


def select_targets(
    ego: np.ndarray, other: np.ndarray, rows: dict[str, np.ndarray], cfg: PreprocessConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(ego rows, target rows) of the samples among candidate pairs, PiP's 8-target rule.

    Ego: full future. Target: full history and future, inside A_tar around the ego, in the ego's
    lane (nearest ahead, nearest behind) or an adjacent one (up to max_targets_adjacent_lane
    nearest each); at most max_targets per ego, nearest first. Sorted by (ego, distance).
    """
    start, end = rows["track_start"], rows["track_end"]
    pos = rows["pos"]
    dx = pos[other, 0] - pos[ego, 0]
    dy = pos[other, 1] - pos[ego, 1]
    dlane = rows["lane"][other].astype(np.int64) - rows["lane"][ego]
    ok = (
        (end[ego] - ego >= cfg.future_steps)
        & (other - start[other] >= cfg.history_steps - 1)
        & (end[other] - other >= cfg.future_steps)
        & (np.abs(dy) <= cfg.target_area_length_m / 2.0)
        & (np.abs(dx) <= cfg.target_area_width_m / 2.0)
        & (np.abs(dlane) <= 1)
    )
    ego, other, dx, dy, dlane = ego[ok], other[ok], dx[ok], dy[ok], dlane[ok]
    category = np.where(
        dlane == 0,
        np.where(dy > 0, TARGET_AHEAD, TARGET_BEHIND),
        np.where(dlane < 0, TARGET_LEFT, TARGET_RIGHT),
    )
    adjacent = cfg.max_targets_adjacent_lane
    cap = np.array([1, 1, adjacent, adjacent], dtype=np.int64)[category]
    dist = np.hypot(dx, dy)
    order, rank = group_rank([ego, category], dist)
    order = order[rank < cap[order]]
    ego, other, dist = ego[order], other[order], dist[order]
    order, rank = group_rank([ego], dist)
    order = order[rank < cfg.max_targets]
    return ego[order], other[order]


def neighbour_csr(
    centre: np.ndarray,
    other: np.ndarray,
    used: np.ndarray,
    rows: dict[str, np.ndarray],
    cfg: PreprocessConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR (ptr (R+1,), nbr_row (M,), nbr_cell (M,)) of the grid neighbours of the `used` rows."""
    keep = used[centre]
    centre, other = centre[keep], other[keep]
    pos, lane = rows["pos"], rows["lane"]
    dx = pos[other, 0] - pos[centre, 0]
    dy = pos[other, 1] - pos[centre, 1]
    dlane = lane[other].astype(np.int64) - lane[centre]
    cell, inside = grid_cells(dx, dy, dlane, cfg.grid)
    inside &= cell != cfg.grid.centre_cell
    centre, other, cell = centre[inside], other[inside], cell[inside]
    order, rank = group_rank([centre, cell], np.hypot(dx[inside], dy[inside]))
    order = order[rank == 0]
    centre, other, cell = centre[order], other[order], cell[order]
    ptr = np.zeros(used.shape[0] + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(np.bincount(centre, minlength=used.shape[0]))
    return ptr, other.astype(np.int32), cell.astype(np.int16)


def recording_arrays(recording: Recording, index: int, cfg: PreprocessConfig) -> dict[str, np.ndarray]:
    """All arrays of one recording (row indices local to it)."""
    source = recording.source or recording.name
    raw = downsampled_rows(recording.tracks, recording.frame_rate, cfg, source)
    step = downsample_step(recording.frame_rate, cfg.sample_rate_hz, source)
    starts, ends = segment_bounds(raw["vehicle"], raw["frame"], step)
    lengths = ends - starts
    rows = {
        "pos": np.stack([raw["x"], raw["y"]], axis=1),
        "lane": raw["lane"].astype(np.int64),
        "track_start": np.repeat(starts, lengths),
        "track_end": np.repeat(ends - 1, lengths),
    }
    half_len, half_wid = grid_half_extent_m(cfg.grid)
    half_len = max(half_len, cfg.target_area_length_m / 2.0)
    half_wid = max(half_wid, cfg.target_area_width_m / 2.0)
    first, second = pairs_within(raw["frame"] // step, raw["x"], raw["y"], half_len, half_wid)
    ego, target = select_targets(first, second, rows, cfg)
    tpos, epos = rows["pos"][target], rows["pos"][ego]
    dlane = rows["lane"][ego] - rows["lane"][target]
    ego_cell, _ = grid_cells(epos[:, 0] - tpos[:, 0], epos[:, 1] - tpos[:, 1], dlane, cfg.grid, clip=True)
    keep = ego_cell != cfg.grid.centre_cell
    ego, target, ego_cell = ego[keep], target[keep], ego_cell[keep]
    if cfg.split_by == "time":
        frame = raw["frame"]
        split = time_split(
            frame[target],
            int(frame.min()) if frame.size else 0,
            int(frame.max()) if frame.size else 0,
            cfg.split,
            (cfg.history_steps - 1) * step,
            cfg.future_steps * step,
        )
        inside = split >= 0  # samples whose window crosses a block boundary are dropped
        ego, target, ego_cell, smp_split = ego[inside], target[inside], ego_cell[inside], split[inside]
    else:
        smp_split = vehicle_split(raw["vehicle"], cfg.split, cfg.split_seed, recording.name)[target]
    used = np.zeros(raw["frame"].shape[0], dtype=bool)
    used[target] = True
    ptr, nbr_row, nbr_cell = neighbour_csr(first, second, used, rows, cfg)
    rate = cfg.sample_rate_hz
    start, end = rows["track_start"], rows["track_end"]
    lat = lateral_labels(target, rows["lane"], start, end, round(cfg.lane_change_window_s * rate))
    lon = longitudinal_labels(
        target,
        raw["speed"],
        start,
        end,
        round(cfg.brake_past_s * rate),
        round(cfg.brake_future_s * rate),
        cfg.brake_ratio,
    )
    n = raw["frame"].shape[0]
    return {
        "row_pos": rows["pos"].astype(np.float32),
        "row_speed": raw["speed"].astype(np.float32),
        "row_accel": raw["accel"].astype(np.float32),
        "row_lane": raw["lane"].astype(np.int16),
        "row_vehicle": raw["vehicle"].astype(np.int64),
        "row_frame": raw["frame"].astype(np.int64),
        "row_recording": np.full(n, index, dtype=np.int16),
        "row_track_start": start.astype(np.int64),
        "row_track_end": end.astype(np.int64),
        "nbr_ptr": ptr,
        "nbr_row": nbr_row,
        "nbr_cell": nbr_cell,
        "smp_target": target.astype(np.int32),
        "smp_ego": ego.astype(np.int32),
        "smp_ego_cell": ego_cell.astype(np.int16),
        "smp_lat": lat.astype(np.int8),
        "smp_lon": lon.astype(np.int8),
        "smp_relation": ego_relations(ego, target, first, second, rows["pos"], rows["lane"]),
        "smp_split": smp_split.astype(np.int8),
    }


def concat_parts(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate per-recording arrays, shifting row and neighbour offsets."""
    row_offsets = np.cumsum([0] + [p["row_frame"].shape[0] for p in parts])
    nbr_offsets = np.cumsum([0] + [p["nbr_row"].shape[0] for p in parts])
    shifted = {"row_track_start", "row_track_end", "nbr_row", "smp_target", "smp_ego"}
    out: dict[str, np.ndarray] = {}
    for key in (*ROW_KEYS, "nbr_row", "nbr_cell", *SAMPLE_KEYS):
        dtype = parts[0][key].dtype if parts else np.int64
        pieces = [p[key] + (row_offsets[i] if key in shifted else 0) for i, p in enumerate(parts)]
        out[key] = np.concatenate(pieces).astype(dtype) if pieces else np.zeros(0, dtype)
    ptrs = [p["nbr_ptr"][:-1] + nbr_offsets[i] for i, p in enumerate(parts)]
    out["nbr_ptr"] = np.concatenate([*ptrs, [nbr_offsets[-1]]]).astype(np.int64)
    if not parts:
        out["row_pos"] = np.zeros((0, 2), np.float32)
    return out


def build_arrays(
    recordings: Iterable[Recording],
    cfg: PreprocessConfig,
    progress: Callable[[Iterable[Recording]], Iterable[Recording]] | None = None,
) -> dict[str, np.ndarray]:
    """Every array of a dataset from its recordings (see the module docstring)."""
    recordings = list(recordings)
    names = [r.name for r in recordings]
    if len(set(names)) != len(names):
        raise ValueError(f"recording names must be unique, got {names}")
    iterable = progress(recordings) if progress is not None else recordings
    parts = [recording_arrays(rec, i, cfg) for i, rec in enumerate(iterable)]
    out = concat_parts(parts)
    out["recording_names"] = np.array(names, dtype=str)
    out["preprocess_json"] = np.array(json.dumps(cfg.to_dict(), sort_keys=True))
    return out


def verify_arrays(arrays: dict[str, np.ndarray]) -> None:
    """Raise CorruptCacheError at the first array missing, of the wrong length, indexing outside
    the rows, or (positions, speeds, accelerations) not finite."""

    def fail(problem: str) -> None:
        raise CorruptCacheError(f"inconsistent cache arrays: {problem}")

    required = (
        *ROW_KEYS,
        "nbr_ptr",
        "nbr_row",
        "nbr_cell",
        *SAMPLE_KEYS,
        "recording_names",
        "preprocess_json",
    )
    missing = [key for key in required if key not in arrays]
    if missing:
        fail(f"missing {', '.join(missing)}")
    rows, neighbours = arrays["row_frame"].shape[0], arrays["nbr_row"].shape[0]
    samples = arrays["smp_target"].shape[0]
    lengths = {**dict.fromkeys(ROW_KEYS, rows), **dict.fromkeys(SAMPLE_KEYS, samples)}
    lengths.update(nbr_ptr=rows + 1, nbr_cell=neighbours)
    for key, length in lengths.items():
        if arrays[key].shape[0] != length:
            fail(f"{key} has {arrays[key].shape[0]} entries, expected {length}")
    if int(arrays["nbr_ptr"][-1]) != neighbours:
        fail(f"nbr_ptr ends at {int(arrays['nbr_ptr'][-1])}, expected {neighbours}")
    for key in ("row_track_start", "row_track_end", "nbr_row", "smp_target", "smp_ego"):
        values = arrays[key]
        if values.size and (int(values.min()) < 0 or int(values.max()) >= rows):
            fail(f"{key} indexes outside the {rows} rows")
    for key in ("row_pos", "row_speed", "row_accel"):
        if not np.isfinite(arrays[key]).all():
            fail(f"{key} holds non-finite values")


def split_leakage(arrays: dict[str, np.ndarray]) -> dict[str, int]:
    """How much of the test split the training split sees: distinct test target rows that are
    the ego row of a training sample (their exact future is that sample's plan), and the
    neighbour entries of the training samples that are test target vehicles."""
    split, target, ego = arrays["smp_split"], arrays["smp_target"], arrays["smp_ego"]
    vehicle = (arrays["row_recording"].astype(np.int64) << 40) + arrays["row_vehicle"]  # (R,)
    train, test = split == SPLIT_NAMES.index("train"), split == SPLIT_NAMES.index("test")
    test_rows = np.unique(target[test])
    _, entry = expand_csr(arrays["nbr_ptr"], target[train].astype(np.int64))  # per training sample
    neighbours = arrays["nbr_row"][entry]
    test_vehicles = np.unique(vehicle[test_rows])
    return {
        "test_target_rows": int(test_rows.shape[0]),
        "test_target_rows_as_train_ego": int(np.isin(test_rows, ego[train]).sum()),
        "train_neighbour_entries": int(neighbours.shape[0]),
        "train_neighbour_entries_of_test_vehicles": int(np.isin(vehicle[neighbours], test_vehicles).sum()),
    }


def summarize(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """Counts a user checks after preprocessing: vehicles, samples per split and class."""
    rec, veh = arrays["row_recording"].astype(np.int64), arrays["row_vehicle"]
    vehicles = int(np.unique((rec << 40) + veh).shape[0])
    start = arrays["row_track_start"]
    lane = arrays["row_lane"]
    same_track = np.arange(1, lane.shape[0]) > start[1:]
    lane_changes = int(np.count_nonzero(same_track & (lane[1:] != lane[:-1])))
    split = arrays["smp_split"]
    classes = maneuver_class(arrays["smp_lat"], arrays["smp_lon"])
    per_class = np.bincount(classes, minlength=len(MANEUVER_NAMES))
    return {
        "recordings": [str(n) for n in arrays["recording_names"]],
        "vehicles": vehicles,
        "rows": int(lane.shape[0]),
        "samples": int(split.shape[0]),
        "samples_per_split": {name: int(np.count_nonzero(split == i)) for i, name in enumerate(SPLIT_NAMES)},
        "lane_changes": lane_changes,
        "samples_per_maneuver": {name: int(c) for name, c in zip(MANEUVER_NAMES, per_class, strict=True)},
        "samples_per_relation": {
            name: int(np.count_nonzero(arrays["smp_relation"] == i)) for i, name in enumerate(RELATION_NAMES)
        },
        "neighbours": int(arrays["nbr_row"].shape[0]),
        "split_by": str(json.loads(str(arrays["preprocess_json"])).get("split_by", "vehicle")),
        "leakage": split_leakage(arrays),
    }
