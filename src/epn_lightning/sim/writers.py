"""Convert a simulated FCD table (see `simulate.read_fcd`) into the raw highD and NGSIM formats.

The FCD table has one row per (vehicle, step): `vid`, `step`, front-centre `x`/`y` in SUMO
coordinates (metres, y up), `heading` (rad, 0 = +x), `speed`, `accel`, `lane` (SUMO lane id),
`vclass`, `length`, `width`; sorted by (vid, step). All conversions are vectorised.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning.atomic import atomic_write_bytes
from epn_lightning.data.plausibility import MAX_ACCEL_M_S2
from epn_lightning.units import FT_TO_M

HIGHD_TRACK_COLUMNS = [
    "frame", "id", "x", "y", "width", "height", "xVelocity", "yVelocity", "xAcceleration",
    "yAcceleration", "frontSightDistance", "backSightDistance", "dhw", "thw", "ttc",
    "precedingXVelocity", "precedingId", "followingId", "leftPrecedingId", "leftAlongsideId",
    "leftFollowingId", "rightPrecedingId", "rightAlongsideId", "rightFollowingId", "laneId",
]  # fmt: skip
HIGHD_META_COLUMNS = [
    "id", "width", "height", "initialFrame", "finalFrame", "numFrames", "class", "drivingDirection",
    "traveledDistance", "minXVelocity", "maxXVelocity", "meanXVelocity", "minDHW", "minTHW", "minTTC",
    "numLaneChanges",
]  # fmt: skip
NGSIM_COLUMNS = [
    "Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y", "Global_X",
    "Global_Y", "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID", "Preceding",
    "Following", "Space_Headway", "Time_Headway",
]  # fmt: skip
NGSIM_NO_HEADWAY_S = 9999.99
NGSIM_GLOBAL_TIME0_MS = 1118847600000  # a fixed epoch (ms) for Global_Time
NGSIM_GLOBAL_ORIGIN_FT = (6451000.0, 1873000.0)
NGSIM_POSITION_NOISE_FT = 0.3  # std of the measurement noise on Local_X / Local_Y
NGSIM_NOISE_CORRELATION_STEPS = 2.5  # Gaussian kernel std (frames) of the noise's time correlation
HIGHD_TOP_MARGIN_M = 8.0  # image y of the topmost lane marking


# ---------------------------------------------------------------------------------------------
# generic helpers
# ---------------------------------------------------------------------------------------------


def gzip_deterministic(data: bytes) -> bytes:
    """gzip with a zero timestamp and no file name, so equal input gives equal bytes."""
    return gzip.compress(data, compresslevel=9, mtime=0)


def table_bytes(table: pd.DataFrame, sep: str, header: bool) -> bytes:
    """CSV text of `table` (floats already rounded; -0.0 printed as 0.0)."""
    clean = table.copy()
    floats = clean.select_dtypes("float").columns
    clean[floats] = clean[floats] + 0.0
    return clean.to_csv(sep=sep, header=header, index=False, lineterminator="\n").encode("ascii")


def per_vehicle_gradient(
    values: np.ndarray, vid: np.ndarray, dt: float, backward: bool = False
) -> np.ndarray:
    """d(values)/dt per vehicle (rows sorted by vehicle then time): central differences inside a
    track, one-sided at its ends, 0 for one-row tracks. `backward`: (v[i] - v[i-1]) / dt, 0 at
    a track's first row, so no row reads a later one: paired worlds then share every value up
    to the time they part."""
    n = len(values)
    out = np.zeros(n)
    if n < 2:
        return out
    same_next = np.zeros(n, bool)
    same_next[:-1] = vid[1:] == vid[:-1]
    same_prev = np.zeros(n, bool)
    same_prev[1:] = same_next[:-1]
    if backward:
        same_next[:] = False
    nxt = np.where(same_next, np.roll(values, -1), values)
    prv = np.where(same_prev, np.roll(values, 1), values)
    span = (same_next.astype(float) + same_prev.astype(float)) * dt
    np.divide(nxt - prv, span, out=out, where=span > 0)
    return out


def lane_changes(lane: np.ndarray, vid: np.ndarray) -> np.ndarray:
    """1 where a row's lane differs from the previous row of the same vehicle, else 0."""
    out = np.zeros(len(lane), np.int64)
    out[1:] = (lane[1:] != lane[:-1]) & (vid[1:] == vid[:-1])
    return out


@dataclass(frozen=True)
class Neighbours:
    """Row indices (-1 = none) of each row's neighbours in the same frame."""

    preceding: np.ndarray
    following: np.ndarray
    left_preceding: np.ndarray
    left_alongside: np.ndarray
    left_following: np.ndarray
    right_preceding: np.ndarray
    right_alongside: np.ndarray
    right_following: np.ndarray


def find_neighbours(
    frame: np.ndarray,
    lane: np.ndarray,
    s: np.ndarray,
    length: np.ndarray,
    left: np.ndarray,
    right: np.ndarray,
) -> Neighbours:
    """Neighbours by frame and lane; `s` is the longitudinal centre along travel, `left`/`right`
    the adjacent lane ids (any id no vehicle uses means no lane). Side neighbours whose extent
    overlaps the vehicle's are alongside; the next ones ahead/behind are preceding/following."""
    n = len(s)
    s0 = s - (s.min() if n else 0.0)
    span = 2.0 ** np.ceil(np.log2(max(float(s0.max()) if n else 1.0, 1.0) + 2.0))
    groups_per_frame = int(max(lane.max(), left.max(), right.max()) if n else 0) + 2

    def group(lane_ids: np.ndarray) -> np.ndarray:
        return frame.astype(np.int64) * groups_per_frame + lane_ids.astype(np.int64) + 1

    own = group(lane)
    order = np.lexsort((s0, own))
    key_sorted = own[order] * span + s0[order]
    grp_sorted = own[order]
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)

    def lookup(pos: np.ndarray, want: np.ndarray) -> np.ndarray:
        ok = (pos >= 0) & (pos < n)
        safe = np.clip(pos, 0, max(n - 1, 0))
        ok &= grp_sorted[safe] == want if n else ok
        return np.where(ok, order[safe], -1)

    preceding = lookup(rank + 1, own)
    following = lookup(rank - 1, own)

    def side(lane_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        want = group(lane_ids)
        pos = np.searchsorted(key_sorted, want * span + s0, side="left")
        ahead, behind = lookup(pos, want), lookup(pos - 1, want)

        def overlaps(idx: np.ndarray) -> np.ndarray:
            j = np.clip(idx, 0, None)
            return (idx >= 0) & (np.abs(s[j] - s) < 0.5 * (length[j] + length))

        ov_a, ov_b = overlaps(ahead), overlaps(behind)
        alongside = np.where(ov_a, ahead, np.where(ov_b, behind, -1))
        prec = np.where(ov_a, lookup(pos + 1, want), ahead)
        foll = np.where(ov_b, lookup(pos - 2, want), behind)
        return prec, alongside, foll

    lp, la, lf = side(left)
    rp, ra, rf = side(right)
    return Neighbours(preceding, following, lp, la, lf, rp, ra, rf)


def vehicle_ids(fcd: pd.DataFrame, renumber: bool) -> np.ndarray:
    """(R,) int64 written vehicle id of each row: 1.. by first appearance in the observed section
    when `renumber`, else the table's own `vid` (ids a caller fixed, e.g. paired worlds)."""
    if not renumber:
        return fcd["vid"].to_numpy(np.int64)
    first = fcd.groupby("vid")["step"].min().sort_values(kind="stable")
    new_id = pd.Series(np.arange(1, len(first) + 1), index=first.index)
    return new_id.loc[fcd["vid"].to_numpy()].to_numpy()


def ids_of(index: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Vehicle ids of row indices (0 where the index is -1)."""
    return np.where(index >= 0, ids[np.clip(index, 0, None)], 0)


def _centre(fcd: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Box centre from the front-centre position and heading."""
    half = 0.5 * fcd["length"].to_numpy()
    h = fcd["heading"].to_numpy()
    return fcd["x"].to_numpy() - half * np.cos(h), fcd["y"].to_numpy() - half * np.sin(h)


# ---------------------------------------------------------------------------------------------
# highD
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HighDGeometry:
    """Observed section and lane markings (image y, metres, pointing down)."""

    x0: float  # SUMO x of image x = 0
    x1: float
    y_top: float  # SUMO y of image y = 0
    upper_markings: tuple[float, ...]
    lower_markings: tuple[float, ...]

    @classmethod
    def from_lanes(cls, lanes: pd.DataFrame, obs: tuple[float, float]) -> HighDGeometry:
        def borders(edge: str) -> np.ndarray:
            sel = lanes[lanes["edge"] == edge].sort_values("y")
            y, w = sel["y"].to_numpy(), sel["width"].to_numpy()
            inner = 0.5 * (y[1:] + y[:-1])
            return np.concatenate([[y[0] - w[0] / 2], inner, [y[-1] + w[-1] / 2]])

        west, east = borders("west"), borders("east")
        y_top = float(west.max()) + HIGHD_TOP_MARGIN_M
        upper = tuple(float(v) for v in np.sort(np.round(y_top - west, 2)))
        lower = tuple(float(v) for v in np.sort(np.round(y_top - east, 2)))
        return cls(obs[0], obs[1], y_top, upper, lower)


def highd_tables(
    fcd: pd.DataFrame, geo: HighDGeometry, frame_rate: float, renumber: bool = True, backward: bool = False
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """(tracks, tracksMeta, recordingMeta) of a two-carriageway FCD table (ids: `vehicle_ids`;
    accelerations by `per_vehicle_gradient`, `backward` differences if asked)."""
    dt = 1.0 / frame_rate
    xc, yc = _centre(fcd)
    x_img, y_img = xc - geo.x0, geo.y_top - yc
    inside = (x_img >= 0) & (x_img <= geo.x1 - geo.x0)
    f = fcd.loc[inside].reset_index(drop=True)
    x_img, y_img = x_img[inside], y_img[inside]
    ids = vehicle_ids(f, renumber)
    order = np.lexsort((f["step"].to_numpy(), ids))
    f, x_img, y_img, ids = f.iloc[order].reset_index(drop=True), x_img[order], y_img[order], ids[order]

    direction = np.where(f["lane"].str.startswith("west").to_numpy(), 1, 2)
    length, width = f["length"].to_numpy(), f["width"].to_numpy()
    speed, h = f["speed"].to_numpy(), f["heading"].to_numpy()
    vx, vy = speed * np.cos(h), -speed * np.sin(h)  # image y points down
    # differences over one 25 Hz frame of a heading SUMO's sublane model turns within a step can
    # pass the readers' physical bound; such a value is cut to it, so every written file reads
    ax, ay = (
        np.clip(per_vehicle_gradient(v, ids, dt, backward), -MAX_ACCEL_M_S2, MAX_ACCEL_M_S2) for v in (vx, vy)
    )
    upper, lower = np.asarray(geo.upper_markings), np.asarray(geo.lower_markings)
    lane_up = np.clip(np.searchsorted(upper, y_img) + 1, 2, len(upper))
    lane_low = np.clip(
        np.searchsorted(lower, y_img) + len(upper) + 1, len(upper) + 2, len(upper) + len(lower)
    )
    lane = np.where(direction == 1, lane_up, lane_low)
    frame = f["step"].to_numpy() + 1
    s = np.where(direction == 2, x_img, -x_img)  # along travel
    left = np.where(direction == 2, lane - 1, lane + 1)
    right = np.where(direction == 2, lane + 1, lane - 1)
    nb = find_neighbours(frame, lane, s, length, left, right)

    section = geo.x1 - geo.x0
    front_sight = np.where(direction == 2, section - x_img, x_img)
    has_prec = nb.preceding >= 0
    j = np.clip(nb.preceding, 0, None)
    gap = np.where(has_prec, np.maximum(s[j] - 0.5 * length[j] - (s + 0.5 * length), 0.0), 0.0)
    abs_v = np.abs(vx)
    thw = np.where(has_prec & (abs_v > 0.01), gap / np.maximum(abs_v, 0.01), 0.0)
    closing = abs_v - np.abs(vx[j])
    ttc = np.where(has_prec & (closing > 0.01), gap / np.maximum(closing, 0.01), 0.0)

    r2 = lambda a: np.round(a, 2)  # noqa: E731
    tracks = pd.DataFrame(
        {
            "frame": frame,
            "id": ids,
            "x": r2(x_img - 0.5 * length),
            "y": r2(y_img - 0.5 * width),
            "width": r2(length),
            "height": r2(width),
            "xVelocity": r2(vx),
            "yVelocity": r2(vy),
            "xAcceleration": r2(ax),
            "yAcceleration": r2(ay),
            "frontSightDistance": r2(front_sight),
            "backSightDistance": r2(section - front_sight),
            "dhw": r2(gap),
            "thw": r2(thw),
            "ttc": r2(ttc),
            "precedingXVelocity": r2(np.where(has_prec, vx[j], 0.0)),
            "precedingId": ids_of(nb.preceding, ids),
            "followingId": ids_of(nb.following, ids),
            "leftPrecedingId": ids_of(nb.left_preceding, ids),
            "leftAlongsideId": ids_of(nb.left_alongside, ids),
            "leftFollowingId": ids_of(nb.left_following, ids),
            "rightPrecedingId": ids_of(nb.right_preceding, ids),
            "rightAlongsideId": ids_of(nb.right_alongside, ids),
            "rightFollowingId": ids_of(nb.right_following, ids),
            "laneId": lane,
        }
    )[HIGHD_TRACK_COLUMNS]
    meta = _highd_meta(tracks, direction, f["vclass"].to_numpy())
    rec = _highd_recording_meta(tracks, meta, frame_rate, geo)
    return tracks, meta, rec


def _highd_meta(tracks: pd.DataFrame, direction: np.ndarray, vclass: np.ndarray) -> pd.DataFrame:
    t = tracks.assign(
        dir=direction,
        cls=vclass,
        absvx=tracks["xVelocity"].abs(),
        lc=lane_changes(tracks["laneId"].to_numpy(), tracks["id"].to_numpy()),
        dhw_pos=tracks["dhw"].where(tracks["precedingId"] > 0),
        thw_pos=tracks["thw"].where(tracks["precedingId"] > 0),
        ttc_pos=tracks["ttc"].where(tracks["ttc"] > 0),
    )
    g = t.groupby("id", sort=True)
    meta = pd.DataFrame(
        {
            "width": g["width"].first(),
            "height": g["height"].first(),
            "initialFrame": g["frame"].min(),
            "finalFrame": g["frame"].max(),
            "numFrames": g["frame"].size(),
            "class": np.where(g["cls"].first().to_numpy() == 3, "Truck", "Car"),
            "drivingDirection": g["dir"].first(),
            "traveledDistance": np.round((g["x"].last() - g["x"].first()).abs(), 2),
            "minXVelocity": g["absvx"].min(),
            "maxXVelocity": g["absvx"].max(),
            "meanXVelocity": np.round(g["absvx"].mean(), 2),
            "minDHW": g["dhw_pos"].min().fillna(-1.0),
            "minTHW": g["thw_pos"].min().fillna(-1.0),
            "minTTC": g["ttc_pos"].min().fillna(-1.0),
            "numLaneChanges": g["lc"].sum(),
        }
    )
    return meta.reset_index()[HIGHD_META_COLUMNS]


def _highd_recording_meta(
    tracks: pd.DataFrame, meta: pd.DataFrame, frame_rate: float, geo: HighDGeometry
) -> pd.DataFrame:
    n_frames = int(tracks["frame"].max()) if len(tracks) else 0
    return pd.DataFrame(
        {
            "id": [1],
            "frameRate": [int(round(frame_rate))],
            "locationId": [1],
            "speedLimit": [-1.0],
            "month": ["01.2025"],
            "weekDay": ["Mon"],
            "startTime": ["08:00"],
            "duration": [round(n_frames / frame_rate, 2)],
            "totalDrivenDistance": [round(float(meta["traveledDistance"].sum()), 2)],
            "totalDrivenTime": [round(float(meta["numFrames"].sum()) / frame_rate, 2)],
            "numVehicles": [len(meta)],
            "numCars": [int((meta["class"] == "Car").sum())],
            "numTrucks": [int((meta["class"] == "Truck").sum())],
            "upperLaneMarkings": [";".join(f"{v:.2f}" for v in geo.upper_markings)],
            "lowerLaneMarkings": [";".join(f"{v:.2f}" for v in geo.lower_markings)],
        }
    )


def write_highd(
    fcd: pd.DataFrame,
    geo: HighDGeometry,
    out_dir: Path,
    frame_rate: float,
    prefix: str = "01",
    renumber: bool = True,
    backward: bool = False,
) -> list[Path]:
    """Write `{prefix}_tracks.csv.gz`, `{prefix}_tracksMeta.csv`, `{prefix}_recordingMeta.csv`."""
    tracks, meta, rec = highd_tables(fcd, geo, frame_rate, renumber, backward)
    return [
        atomic_write_bytes(
            out_dir / f"{prefix}_tracks.csv.gz", gzip_deterministic(table_bytes(tracks, ",", True))
        ),
        atomic_write_bytes(out_dir / f"{prefix}_tracksMeta.csv", table_bytes(meta, ",", True)),
        atomic_write_bytes(out_dir / f"{prefix}_recordingMeta.csv", table_bytes(rec, ",", True)),
    ]


# ---------------------------------------------------------------------------------------------
# NGSIM
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NgsimGeometry:
    """Observed section (SUMO x-range), left road edge (SUMO y) and SUMO lane -> fixed Lane_ID."""

    x0: float
    x1: float
    y_left: float
    lane_width_ft: float
    max_lane: int  # highest lane number a lateral position can give (6 = auxiliary)
    fixed_lanes: dict[str, int]  # SUMO lane id -> Lane_ID for ramp lanes (7 on-ramp, 8 off-ramp)

    @classmethod
    def from_net(
        cls, lanes: pd.DataFrame, via: dict[str, tuple[str, str]], obs: tuple[float, float]
    ) -> NgsimGeometry:
        fixed = {lid: 7 for lid in lanes.loc[lanes["edge"] == "ramp_in", "lane"]}
        fixed |= {lid: 8 for lid in lanes.loc[lanes["edge"] == "off_ramp", "lane"]}
        fixed |= {v: 7 for v, (a, _) in via.items() if a == "ramp_in"}
        fixed |= {v: 8 for v, (_, b) in via.items() if b == "off_ramp"}
        main = lanes[lanes["edge"] == "aux"]
        width = float(main["width"].iloc[0])
        y_left = float((main["y"] + main["width"] / 2).max())
        return cls(obs[0], obs[1], y_left, width / FT_TO_M, len(main), dict(sorted(fixed.items())))


def correlated_noise(n: int, rng: np.random.Generator, std: float, corr_steps: float) -> np.ndarray:
    """Gaussian noise with std `std` and a Gaussian time correlation of `corr_steps` samples."""
    from scipy.ndimage import gaussian_filter1d

    white = rng.standard_normal(n + 8 * int(np.ceil(corr_steps)))
    smooth = gaussian_filter1d(white, corr_steps, mode="wrap")[:n]
    scale = np.sqrt(2.0 * np.sqrt(np.pi) * corr_steps)  # unit variance after filtering
    return std * scale * smooth


def ngsim_table(
    fcd: pd.DataFrame,
    geo: NgsimGeometry,
    step_length: float,
    rng: np.random.Generator,
    renumber: bool = True,
    noise_ft: float | None = None,
    backward: bool = False,
) -> pd.DataFrame:
    """The 18 NGSIM columns (feet, 10 Hz frames from 1), sorted by (Vehicle_ID, Frame_ID); ids
    as `vehicle_ids`, positions with correlated measurement noise of std `noise_ft` (None:
    NGSIM_POSITION_NOISE_FT), v_Vel and v_Acc differentiated from them, or with `backward` the
    simulator's own speed and acceleration (which read no later row)."""
    local_y_true = (fcd["x"].to_numpy() - geo.x0) / FT_TO_M  # front bumper, along travel
    inside = (local_y_true >= 0) & (local_y_true <= (geo.x1 - geo.x0) / FT_TO_M)
    f = fcd.loc[inside].reset_index(drop=True)
    ids = vehicle_ids(f, renumber)
    order = np.lexsort((f["step"].to_numpy(), ids))
    f, ids = f.iloc[order].reset_index(drop=True), ids[order]
    n = len(f)

    lx_true = (geo.y_left - f["y"].to_numpy()) / FT_TO_M  # front centre, from the left edge
    ly_true = (f["x"].to_numpy() - geo.x0) / FT_TO_M
    lane_geo = np.clip(np.floor(lx_true / geo.lane_width_ft).astype(np.int64) + 1, 1, geo.max_lane)
    fixed = f["lane"].map(geo.fixed_lanes).to_numpy()
    lane = np.where(pd.isna(fixed), lane_geo, np.nan_to_num(fixed.astype(float))).astype(np.int64)

    noise_ft = NGSIM_POSITION_NOISE_FT if noise_ft is None else noise_ft
    lx = lx_true + correlated_noise(n, rng, noise_ft, NGSIM_NOISE_CORRELATION_STEPS)
    ly = ly_true + correlated_noise(n, rng, noise_ft, NGSIM_NOISE_CORRELATION_STEPS)
    lx, ly = np.round(lx, 2), np.round(ly, 2)
    if backward:  # the simulator's own speed and acceleration: no row reads a later one
        vel = np.round(f["speed"].to_numpy() / FT_TO_M, 2)
        acc = np.round(f["accel"].to_numpy() / FT_TO_M, 3)
    else:
        vel = np.hypot(per_vehicle_gradient(lx, ids, step_length), per_vehicle_gradient(ly, ids, step_length))
        vel = np.round(vel, 2)
        acc = np.round(per_vehicle_gradient(vel, ids, step_length), 3)

    frame = f["step"].to_numpy() + 1
    length_ft, width_ft = f["length"].to_numpy() / FT_TO_M, f["width"].to_numpy() / FT_TO_M
    centre = ly - 0.5 * length_ft
    no_lane = np.full(n, -10)
    nb = find_neighbours(frame, lane, centre, length_ft, no_lane, no_lane)
    has_prec = nb.preceding >= 0
    headway = np.where(has_prec, np.maximum(ly[np.clip(nb.preceding, 0, None)] - ly, 0.0), 0.0)
    moving = has_prec & (vel > 0.1)
    time_headway = np.where(moving, headway / np.maximum(vel, 0.1), NGSIM_NO_HEADWAY_S)
    total = pd.Series(ids).map(pd.Series(ids).value_counts()).to_numpy()
    gx0, gy0 = NGSIM_GLOBAL_ORIGIN_FT
    table = pd.DataFrame(
        {
            "Vehicle_ID": ids,
            "Frame_ID": frame,
            "Total_Frames": total,
            "Global_Time": NGSIM_GLOBAL_TIME0_MS + (frame - 1) * int(round(step_length * 1000)),
            "Local_X": lx,
            "Local_Y": ly,
            "Global_X": np.round(gx0 + lx, 2),
            "Global_Y": np.round(gy0 + ly, 2),
            "v_Length": np.round(length_ft, 2),
            "v_Width": np.round(width_ft, 2),
            "v_Class": f["vclass"].to_numpy(),
            "v_Vel": vel,
            "v_Acc": acc,
            "Lane_ID": lane,
            "Preceding": ids_of(nb.preceding, ids),
            "Following": ids_of(nb.following, ids),
            "Space_Headway": np.round(headway, 2),
            "Time_Headway": np.round(time_headway, 2),
        }
    )
    return table[NGSIM_COLUMNS]


def write_ngsim(
    fcd: pd.DataFrame,
    geo: NgsimGeometry,
    path: Path,
    step_length: float,
    rng: np.random.Generator,
    renumber: bool = True,
    noise_ft: float | None = None,
    backward: bool = False,
) -> Path:
    """Write the NGSIM table (whitespace-separated, no header; gzip when `path` ends in .gz)."""
    table = ngsim_table(fcd, geo, step_length, rng, renumber, noise_ft, backward)
    data = table_bytes(table, " ", False)
    return atomic_write_bytes(path, gzip_deterministic(data) if path.suffix == ".gz" else data)
