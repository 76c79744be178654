"""Reader for highD recordings (`XX_tracks.csv`, `XX_tracksMeta.csv`, `XX_recordingMeta.csv`).

Each recording splits into two direction-recordings, `XX_upper` (drivingDirection 1, upper
lanes, moving left in the image) and `XX_lower` (drivingDirection 2, moving right). Image axes
have y pointing down and `x, y` is the box's top-left corner; the box centre is
(x + width/2, y + height/2), where highD's `width` is the vehicle length and `height` its width.

Canonical frame per direction (travel along +y, x increasing to the driver's right):
- lower (moving +x_img): y = x_centre, x = y_centre - lowerLaneMarkings[0]
- upper (moving -x_img): y = -x_centre, x = upperLaneMarkings[-1] - y_centre
So x is the lateral distance from the road edge on the driver's left (the marking next to the
median for both directions, as NGSIM's Local_X), and upper-direction y is negative.

The two metadata files are read by data/highd_meta.py.
"""

import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning.data.errors import DataFormatError, PlausibilityWarning, SkippedFileWarning, UnitsWarning
from epn_lightning.data.highd_meta import meta_disagreements, read_recording_meta, read_tracks_meta
from epn_lightning.data.plausibility import (
    MAX_ACCEL_M_S2,
    MAX_LATERAL_M,
    MAX_LONGITUDINAL_M,
    MAX_SPEED_M_S,
    count_and_warn,
    position_jumps,
    require_within,
    split_track_ids,
)
from epn_lightning.data.rawchecks import (
    check_frame_order,
    drop_identical_duplicates,
    numeric_columns,
    require,
    require_columns,
)
from epn_lightning.data.rawio import TextSource, file_stem, files_read, files_under, read_bytes, read_table
from epn_lightning.data.schema import Recording, canonical_tracks
from epn_lightning.errors import InputFileError

TRACKS_COLUMNS: tuple[str, ...] = (
    "frame",
    "id",
    "x",
    "y",
    "width",
    "height",
    "xVelocity",
    "yVelocity",
    "xAcceleration",
    "yAcceleration",
    "laneId",
)
"""The tracks columns the reader uses (the others are allowed and ignored)."""
WRONG_WAY_M_S = 1.0
"""A row moving faster than this against its drivingDirection counts as wrong-way."""
BOUNDS: dict[str, float] = {
    "x": MAX_LONGITUDINAL_M,
    "y": MAX_LATERAL_M,
    "xVelocity": MAX_SPEED_M_S,
    "yVelocity": MAX_SPEED_M_S,
    "xAcceleration": MAX_ACCEL_M_S2,
    "yAcceleration": MAX_ACCEL_M_S2,
}
"""Physical bounds of the tracks columns (data/plausibility.py): image x runs along the road."""
JUMP_SLACK_M = 6.0
"""A vehicle whose box centre moves more than MAX_SPEED_M_S allows in the elapsed frames plus
this many metres between two of its rows has a position jump: its track is split there (as
NGSIM's JUMP_SLACK_FT, 20 ft)."""
FEET_LIKE_LENGTH_M = 10.0
"""A median vehicle length above this many metres suggests the file is not in metres."""

_KINDS = ("tracks", "tracksMeta", "recordingMeta")
_FILE_RE = re.compile(r"^(\d+)_(tracks|tracksMeta|recordingMeta)\.csv(\.gz)?$")


_TRIPLE = "highD recordings (XX_tracks.csv, XX_tracksMeta.csv, XX_recordingMeta.csv, or .csv.gz)"


def _groups(files: list[Path]) -> dict[tuple[Path, str], dict[str, Path]]:
    """(folder, recording prefix) -> {kind: path} of the files named like highD files."""
    groups: dict[tuple[Path, str], dict[str, Path]] = {}
    for path in files:
        if match := _FILE_RE.match(path.name):
            groups.setdefault((path.parent, match[1]), {})[match[2]] = path
    return groups


def highd_raw_files(root: Path) -> list[Path]:
    """The files of the complete highD triples under `root`, sorted; for a single file, its
    recording's companion files beside it. In a directory, any other file (a README, a recording
    lacking a companion) is skipped with a warning naming it; none usable raises
    DataFormatError naming what was found."""
    root = Path(root)
    if root.is_file():
        match = _FILE_RE.match(root.name)
        if match is None:
            return [root]
        return sorted(p for p in root.parent.iterdir() if (m := _FILE_RE.match(p.name)) and m[1] == match[1])
    if not root.is_dir():
        raise InputFileError(root, "a highD file or directory (data.root)", found="no such file or directory")
    files = files_under(root)
    groups = _groups(files)
    complete = {p for g in groups.values() if len(g) == len(_KINDS) for p in g.values()}
    skipped = []
    for path in files:
        if path in complete:
            continue
        match = _FILE_RE.match(path.name)
        if match is None:
            reason = "not named XX_tracks.csv, XX_tracksMeta.csv or XX_recordingMeta.csv"
        else:
            missing = [k for k in _KINDS if k not in groups[(path.parent, match[1])]]
            reason = f"recording {match[1]} lacks its companion {match[1]}_{missing[0]}.csv (or .csv.gz)"
        skipped.append(f"{path.relative_to(root)} ({reason})")
        warnings.warn(f"{path}: skipped, {reason}", SkippedFileWarning, 2)
    if not complete:
        raise DataFormatError(root, _TRIPLE, found="; ".join(skipped) if skipped else "an empty directory")
    return sorted(complete)


def read_highd(root: Path, sample_rate_hz: float | None = None) -> list[Recording]:
    """Both direction-recordings of every highD recording under `root`; with `sample_rate_hz`,
    every frameRate must be an integer multiple of it."""
    return read_highd_files(highd_raw_files(root), sample_rate_hz)


def read_highd_files(paths: list[Path], sample_rate_hz: float | None = None) -> list[Recording]:
    """Both direction-recordings of every highD recording among `paths` (complete triples)."""
    groups = _groups(paths)
    if not groups:
        raise DataFormatError(paths[0] if paths else ".", _TRIPLE, found="no file named so")
    recordings: list[Recording] = []
    seen: dict[str, Path] = {}
    for (folder, prefix), files in sorted(groups.items()):
        missing = [kind for kind in _KINDS if kind not in files]
        if missing:
            raise DataFormatError(
                next(iter(files.values())),
                f"its companion file {prefix}_{missing[0]}.csv (or .csv.gz) in {folder}",
                found="no such file",
            )
        if prefix in seen:
            raise DataFormatError(
                files["tracks"], f"one recording {prefix} under the root", found=str(seen[prefix])
            )
        seen[prefix] = files["tracks"]
        read = read_highd_recording(
            files["tracks"], files["tracksMeta"], files["recordingMeta"], sample_rate_hz
        )
        files_read([files[kind] for kind in _KINDS], sum(len(rec.tracks) for rec in read))
        recordings += read
    return recordings


def read_highd_recording(
    tracks: Path, tracks_meta: Path, recording_meta: Path, sample_rate_hz: float | None = None
) -> list[Recording]:
    """`<id>_upper` (drivingDirection 1) and `<id>_lower` (drivingDirection 2), in that order."""
    tracks, tracks_meta, recording_meta = Path(tracks), Path(tracks_meta), Path(recording_meta)
    frame_rate, upper_marks, lower_marks, rec_id = read_recording_meta(recording_meta, sample_rate_hz)
    meta, meta_src = read_tracks_meta(tracks_meta)
    n_upper, n_lower = upper_marks.size - 1, lower_marks.size - 1
    lanes = {1: (2, n_upper + 1), 2: (n_upper + 3, n_upper + n_lower + 2)}  # laneId ranges per direction

    src = TextSource(tracks, read_bytes(tracks), ",", True)
    frame = read_table(src, None, "a highD tracks CSV")
    require_columns(src, frame, TRACKS_COLUMNS, "a highD tracks file")
    values = numeric_columns(src, frame, TRACKS_COLUMNS, integer={"frame", "id", "laneId"})
    require(
        src, values, values["width"].to_numpy() > 0, "width", "a positive vehicle length (m; highD width)"
    )
    require(
        src, values, values["height"].to_numpy() > 0, "height", "a positive vehicle width (m; highD height)"
    )
    for column, limit in BOUNDS.items():
        require_within(src, values, column, limit, "m, m/s or m/s^2")
    slot = pd.Index(meta["id"]).get_indexer(values["id"])  # (R,) row of each vehicle in tracksMeta
    require(src, values, slot >= 0, "id", f"a vehicle id listed in {tracks_meta.name}")
    values = drop_identical_duplicates(src, values, "id", "frame", TRACKS_COLUMNS)
    check_frame_order(src, values, "id", "frame")
    slot = pd.Index(meta["id"]).get_indexer(values["id"])
    direction = meta["direction"].to_numpy()[slot]
    _check_lanes(src, values, direction, lanes, recording_meta.name)
    canonical = _tracks(values, direction, meta["vclass"].to_numpy()[slot], upper_marks, lower_marks, lanes)
    canonical, jumps = _split_position_jumps(src, values, canonical, frame_rate)
    _warn_units(tracks, canonical)
    xv = values["xVelocity"].to_numpy()
    wrong_way = ((direction == 1) & (xv > WRONG_WAY_M_S)) | ((direction == 2) & (xv < -WRONG_WAY_M_S))
    count_and_warn(
        src, values, wrong_way, f"xVelocity against the vehicle's drivingDirection in {tracks_meta.name}"
    )
    disagree = meta_disagreements(meta_src, meta, values)
    name = _recording_name(tracks, rec_id)
    recordings = []
    for d, side in ((1, "upper"), (2, "lower")):
        checks = {
            "wrong_way_rows": int(np.count_nonzero(wrong_way & (direction == d))),
            "wrong_way_vehicles": int(np.unique(values["id"].to_numpy()[wrong_way & (direction == d)]).size),
            "meta_disagreements": int(np.count_nonzero(disagree & (meta["direction"].to_numpy() == d))),
            "position_jumps": int(np.count_nonzero(jumps & (direction == d))),
        }
        part = canonical_tracks(canonical[direction == d])
        recordings.append(Recording(f"{name}_{side}", frame_rate, part, source=str(tracks), checks=checks))
    return recordings


def _split_position_jumps(
    src: TextSource, values: pd.DataFrame, tracks: pd.DataFrame, frame_rate: float
) -> tuple[pd.DataFrame, np.ndarray]:
    """Split a vehicle's track where its position jumps (faster than MAX_SPEED_M_S allows, plus
    JUMP_SLACK_M): the rows from the jump on get a new id above every id of the file, as NGSIM's
    reused ids do, so no sample holds the jump. Returns the tracks (same rows) and (R,) True at
    each row that starts a split-off track; warned about once, naming the first line."""
    vid, frame = tracks["vehicle_id"].to_numpy(), tracks["frame"].to_numpy()
    order = np.lexsort((frame, vid))  # (R,)
    vid, frame = vid[order], frame[order]
    x, y = tracks["x"].to_numpy()[order], tracks["y"].to_numpy()[order]
    same = vid[1:] == vid[:-1]  # (R-1,)
    new = np.zeros(vid.shape[0], dtype=bool)
    new[1:] = position_jumps(frame, x, y, same, frame_rate, MAX_SPEED_M_S, JUMP_SLACK_M)
    jumps = np.zeros(vid.shape[0], dtype=bool)
    jumps[order] = new
    count = int(np.count_nonzero(new))
    if count == 0:
        return tracks, jumps
    top = int(tracks["vehicle_id"].max())
    new_id = split_track_ids(vid, same, new, top)
    first = src.where(int(values.index[order[int(np.flatnonzero(new)[0])]]))
    warnings.warn(
        f"{src.path}: {count} position jumps faster than {MAX_SPEED_M_S:g} m/s within a vehicle's "
        f"track (first at {first}): split into separate tracks with the new ids {top + 1}..{top + count}",
        PlausibilityWarning,
        stacklevel=3,
    )
    out = tracks.copy()
    out.iloc[order, out.columns.get_loc("vehicle_id")] = new_id
    return out, jumps


def _recording_name(tracks: Path, rec_id: int | None) -> str:
    """The `XX` of `XX_tracks.csv`; else the recordingMeta id as two digits; else the stem."""
    if match := _FILE_RE.match(tracks.name):
        return match[1]
    return f"{rec_id:02d}" if rec_id is not None else file_stem(tracks)


def _check_lanes(
    src: TextSource, values: pd.DataFrame, direction: np.ndarray, lanes: dict[int, tuple[int, int]], meta: str
) -> None:
    """Every laneId lies in its direction's range, derived from the lane markings."""
    lane_id = values["laneId"].to_numpy()
    for d, (lo, hi) in lanes.items():
        ok = (direction != d) | ((lane_id >= lo) & (lane_id <= hi))
        expected = f"a laneId in {lo}..{hi} for drivingDirection {d} (from the lane markings in {meta})"
        require(src, values, ok, "laneId", expected)


def _tracks(
    values: pd.DataFrame,
    direction: np.ndarray,
    vclass: np.ndarray,
    upper_marks: np.ndarray,
    lower_marks: np.ndarray,
    lanes: dict[int, tuple[int, int]],
) -> pd.DataFrame:
    """Box centres flipped into the canonical frame (module docstring); speed, along-track accel."""
    xc = (values["x"] + values["width"] / 2.0).to_numpy()
    yc = (values["y"] + values["height"] / 2.0).to_numpy()
    upper = direction == 1
    vx, vy = values["xVelocity"].to_numpy(), values["yVelocity"].to_numpy()
    speed = np.hypot(vx, vy)
    along = vx * values["xAcceleration"].to_numpy() + vy * values["yAcceleration"].to_numpy()
    accel = np.divide(along, speed, out=np.zeros_like(speed), where=speed > 0)
    lane_id = values["laneId"].to_numpy()
    return pd.DataFrame(
        {
            "vehicle_id": values["id"].to_numpy(),
            "frame": values["frame"].to_numpy(),
            "x": np.where(upper, upper_marks[-1] - yc, yc - lower_marks[0]),
            "y": np.where(upper, -xc, xc),
            "speed": speed,
            "accel": accel,
            "lane": np.where(upper, lanes[1][1] - lane_id + 1, lane_id - lanes[2][0] + 1),
            "vclass": vclass,
            "length": values["width"].to_numpy(),
            "width": values["height"].to_numpy(),
        }
    )


def _warn_units(path: Path, tracks: pd.DataFrame) -> None:
    length = float(tracks["length"].median()) if len(tracks) else 0.0
    if length > FEET_LIKE_LENGTH_M:
        warnings.warn(
            f"{path}: median vehicle length (highD 'width') is {length:.2f}; highD is in metres "
            f"(cars are about 4.5 m long), so this file looks like feet. It is read as metres.",
            UnitsWarning,
            stacklevel=3,
        )
