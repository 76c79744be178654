"""Reader for NGSIM vehicle trajectories (US-101, I-80): raw text files and the portal CSV.

Raw text: whitespace-separated, 18 columns (`NGSIM_COLUMNS`), no header (a header line naming
Vehicle_ID first is tolerated), `.gz` and CRLF accepted; one file is one recording. Portal CSV:
a header with the same names (case-insensitive) plus Location and others; it splits into one
recording per (Location, recording period), see `_periods`. Feet become metres at read time and
the longitudinal position moves from the front bumper to the box centre. A median v_Length
below METRIC_LENGTH_FT (no real traffic has 6-ft cars) warns that the file looks like metres.
"""

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning.data.errors import DataFormatError, PlausibilityWarning, SkippedFileWarning, UnitsWarning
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
from epn_lightning.data.rawio import (
    TextSource,
    file_stem,
    files_read,
    files_under,
    first_line,
    head_bytes,
    read_bytes,
    read_table,
)
from epn_lightning.data.schema import Recording, canonical_tracks
from epn_lightning.errors import InputFileError
from epn_lightning.units import FT_TO_M, NGSIM_FRAME_RATE_HZ

NGSIM_COLUMNS: tuple[str, ...] = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Class",
    "v_Vel",
    "v_Acc",
    "Lane_ID",
    "Preceding",
    "Following",
    "Space_Headway",
    "Time_Headway",
)
INTEGER_COLUMNS = frozenset(
    {"Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "v_Class", "Lane_ID", "Preceding", "Following"}
)
PORTAL_COLUMNS: tuple[str, ...] = (*NGSIM_COLUMNS, "Location")
RAW_SUFFIXES: tuple[str, ...] = (".txt", ".txt.gz", ".csv", ".csv.gz")
PERIOD_GAP_MS = 60_000
"""Portal CSV: a jump in the time of frame 0 longer than this (ms) starts a new recording."""
METRIC_LENGTH_FT = 6.0
"""A median v_Length below this many feet means the file is probably in metres."""
JUMP_SLACK_FT = 20.0
"""A Vehicle_ID whose position moves more than MAX_SPEED_M_S allows in the elapsed frames plus
this many feet (measurement noise) between two rows is another vehicle reusing the id."""

_RAW_WHAT = "18 whitespace-separated NGSIM columns (" + ", ".join(NGSIM_COLUMNS) + ")"
_HIGHD_HEADERS = {
    "xvelocity": "tracks",
    "drivingdirection": "tracksMeta",
    "upperlanemarkings": "recordingMeta",
}


def ngsim_shape(path: Path) -> str | None:
    """None when the file's first line is NGSIM-shaped (18 numbers, the raw header or a portal
    CSV header naming Vehicle_ID); else what was found instead, for the skip warning."""
    if not path.name.lower().endswith(RAW_SUFFIXES):
        return "not a .txt or .csv file (optionally .gz)"
    raw = head_bytes(path)
    if raw is None:
        return None  # a damaged gzip stream: reading it names the problem
    head = first_line(raw)
    if "," in head:
        names = {name.strip().strip('"').lower() for name in head.split(",")}
        return None if "vehicle_id" in names else f"first line {head[:60]!r}"
    tokens = head.split()
    if tokens and tokens[0].lower() == "vehicle_id":
        return None
    numeric = len(tokens) == len(NGSIM_COLUMNS) and all(_is_number(t) for t in tokens)
    return None if numeric else f"first line {head[:60]!r}"


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def ngsim_raw_files(root: Path) -> list[Path]:
    """The NGSIM files under `root`, sorted; a file is itself. In a directory, a file that is
    not one (see `ngsim_shape`: a README, a data dictionary) is skipped with a warning naming
    it; a directory with none raises DataFormatError naming what it holds."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise InputFileError(
            root, "an NGSIM file or directory (data.root)", found="no such file or directory"
        )
    usable, skipped = [], []
    for path in files_under(root):
        reason = ngsim_shape(path)
        if reason is None:
            usable.append(path)
        else:
            skipped.append(f"{path.relative_to(root)} ({reason})")
            warnings.warn(f"{path}: skipped, not an NGSIM trajectory file: {reason}", SkippedFileWarning, 2)
    if not usable:
        raise DataFormatError(
            root,
            "NGSIM trajectory files (" + ", ".join(f"*{s}" for s in RAW_SUFFIXES) + ")",
            found="; ".join(skipped) if skipped else "an empty directory",
        )
    return usable


def read_ngsim_file(path: Path) -> list[Recording]:
    """Read one NGSIM file: raw text -> one recording; portal CSV -> one per location-period."""
    path = Path(path)
    raw = read_bytes(path)
    head = first_line(raw)
    if not head:
        raise DataFormatError(path, _RAW_WHAT, line=1, found="an empty file")
    if "," not in head:
        header = head.split()[0].lower() == "vehicle_id"
        return [_read_raw_text(TextSource(path, raw, None, header))]
    names = {name.strip().strip('"').lower() for name in head.split(",")}
    for marker, kind in _HIGHD_HEADERS.items():
        if marker in names:
            raise DataFormatError(
                path,
                "an NGSIM file (18 whitespace-separated columns, or the portal CSV); "
                f"this looks like a highD {kind} file; use data=highd",
                line=1,
                found=head[:80],
            )
    if "vehicle_id" not in names:
        raise DataFormatError(
            path,
            f"{_RAW_WHAT}, or a portal CSV header naming {', '.join(PORTAL_COLUMNS)}",
            line=1,
            found=head[:80],
        )
    return _read_portal_csv(TextSource(path, raw, ",", True))


def read_ngsim(root: Path) -> list[Recording]:
    """Every recording of every NGSIM file under `root` (or of the one file `root`)."""
    return read_ngsim_files(ngsim_raw_files(root))


def read_ngsim_files(files: list[Path]) -> list[Recording]:
    """Every recording of the given NGSIM files (recording names must not clash)."""
    recordings: list[Recording] = []
    for path in files:
        read = read_ngsim_file(path)
        files_read([path], sum(len(rec.tracks) for rec in read))
        recordings += read
    names = pd.Series([rec.name for rec in recordings])
    clash = names.duplicated().to_numpy()
    if clash.any():
        rec = recordings[int(np.flatnonzero(clash)[0])]
        raise DataFormatError(
            rec.source, "a recording name no other file under the root gives", found=rec.name
        )
    return recordings


def _canonical_names(frame: pd.DataFrame, names: tuple[str, ...]) -> pd.DataFrame:
    """Rename columns that match `names` case-insensitively to their canonical spelling."""
    lookup = {name.lower(): name for name in names}
    return frame.rename(columns={c: lookup.get(c.strip('"').lower(), c) for c in frame.columns})


def _read_raw_text(src: TextSource) -> Recording:
    frame = read_table(src, None if src.header else NGSIM_COLUMNS, _RAW_WHAT)
    if src.header:
        frame = _canonical_names(frame, NGSIM_COLUMNS)
        require_columns(src, frame, NGSIM_COLUMNS, "an NGSIM text file")
    values = _checked_values(src, frame)
    values = drop_identical_duplicates(src, values, "Vehicle_ID", "Frame_ID", NGSIM_COLUMNS)
    check_frame_order(src, values, "Vehicle_ID", "Frame_ID")
    _warn_units(src.path, values)
    values, reused = _split_reused_ids(src, values)
    checks = {**_suspicious(src, values), "reused_vehicle_ids": reused}
    return Recording(
        file_stem(src.path), NGSIM_FRAME_RATE_HZ, _tracks(values), source=str(src.path), checks=checks
    )


def _read_portal_csv(src: TextSource) -> list[Recording]:
    """One recording per (Location, period); see `_periods`. Row order is not checked: portal
    exports are not sorted by vehicle and frame."""
    frame = _canonical_names(read_table(src, None, "an NGSIM portal CSV"), PORTAL_COLUMNS)
    require_columns(src, frame, PORTAL_COLUMNS, "an NGSIM portal CSV")
    values = _checked_values(src, frame)
    location = frame["Location"].astype("string").str.strip().str.lower().str.replace(r"\s+", "-", regex=True)
    require(src, frame, location.fillna("").str.len().to_numpy() > 0, "Location", "a location name")
    _warn_units(src.path, values)
    period, start = _periods(
        location.to_numpy(dtype=str), values["Global_Time"].to_numpy(), values["Frame_ID"].to_numpy()
    )
    recordings = []
    for pid, part in values.groupby(period, sort=True):
        name = f"{location.iloc[int(part.index[0])]}_{start[pid]}"
        part = drop_identical_duplicates(src, part, "Vehicle_ID", "Frame_ID", NGSIM_COLUMNS)
        part, reused = _split_reused_ids(src, part)
        checks = {**_suspicious(src, part), "reused_vehicle_ids": reused}
        recordings.append(
            Recording(name, NGSIM_FRAME_RATE_HZ, _tracks(part), source=str(src.path), checks=checks)
        )
    return recordings


def _periods(location: np.ndarray, time_ms: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, its period id (ordered by location, then time); per period, its first Global_Time.

    A period is what one raw file holds: Frame_ID counts from the period's own start, so the
    time of frame 0, Global_Time - 100 ms * Frame_ID, is the same on all its rows. Periods of a
    location are told apart by that epoch (a jump of more than PERIOD_GAP_MS starts a new one),
    which also separates back-to-back periods whose vehicles overlap in Global_Time.
    """
    codes, _ = pd.factorize(location, sort=True)
    epoch = time_ms - np.round(frame * (1000.0 / NGSIM_FRAME_RATE_HZ)).astype(np.int64)  # (R,) ms
    order = np.lexsort((epoch, codes))  # (R,)
    e, c = epoch[order], codes[order]
    new = np.ones(order.size, dtype=bool)
    new[1:] = (c[1:] != c[:-1]) | (np.diff(e) > PERIOD_GAP_MS)
    period = np.empty(order.size, dtype=np.int64)
    period[order] = np.cumsum(new) - 1
    start = np.minimum.reduceat(time_ms[order], np.flatnonzero(new))  # (P,)
    return period, start


def _checked_values(src: TextSource, frame: pd.DataFrame) -> pd.DataFrame:
    values = numeric_columns(src, frame, NGSIM_COLUMNS, INTEGER_COLUMNS)
    require(src, values, values["v_Length"].to_numpy() > 0, "v_Length", "a positive vehicle length (ft)")
    require(src, values, values["v_Width"].to_numpy() > 0, "v_Width", "a positive vehicle width (ft)")
    require(
        src,
        values,
        values["v_Class"].isin([1, 2, 3]).to_numpy(),
        "v_Class",
        "1 (motorcycle), 2 (car) or 3 (truck)",
    )
    require_within(src, values, "Local_X", MAX_LATERAL_M / FT_TO_M, "ft")
    require_within(src, values, "Local_Y", MAX_LONGITUDINAL_M / FT_TO_M, "ft")
    require_within(src, values, "v_Vel", MAX_SPEED_M_S / FT_TO_M, "ft/s")
    require_within(src, values, "v_Acc", MAX_ACCEL_M_S2 / FT_TO_M, "ft/s^2")
    _require_some_lane(src, values)
    return values


def _require_some_lane(src: TextSource, values: pd.DataFrame) -> None:
    """Refuse a file whose Lane_ID is <= 0 on every row: without lanes every sample would be a
    follower or leader with no lane change (a few such rows are only warned about)."""
    lanes = values["Lane_ID"].to_numpy()
    if lanes.size and bool(np.all(lanes <= 0)):
        error = src.error(
            int(values.index[0]),
            "Lane_ID",
            "lane numbers from 1 (Lane_ID <= 0 on some rows at most)",
            found=f"Lane_ID <= 0 on every one of its {lanes.size} rows (this one: {lanes[0]})",
        )
        error.hint = "the file carries no lanes: lane changes and neighbour relations cannot be derived"
        raise error


def _suspicious(src: TextSource, values: pd.DataFrame) -> dict[str, int]:
    """Counts (each warned about) of rows that read but look wrong."""
    lane = values["Lane_ID"].to_numpy() <= 0
    speed = values["v_Vel"].to_numpy() < 0
    return {
        "lane_id_not_positive": count_and_warn(src, values, lane, "Lane_ID <= 0 (lanes count from 1)"),
        "negative_speed": count_and_warn(src, values, speed, "a negative v_Vel"),
    }


def _split_reused_ids(src: TextSource, values: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """Give a Vehicle_ID's rows after a frame gap or an impossible position jump a new id (above
    every id of the file): a reused id is another vehicle, never merged into one track. Returns
    the rows (same index) and how many tracks got a new id (warned about)."""
    order = np.lexsort((values["Frame_ID"].to_numpy(), values["Vehicle_ID"].to_numpy()))  # (R,)
    vid = values["Vehicle_ID"].to_numpy()[order]
    frame = values["Frame_ID"].to_numpy()[order]
    x, y = values["Local_X"].to_numpy()[order], values["Local_Y"].to_numpy()[order]
    same = vid[1:] == vid[:-1]  # (R-1,)
    jump = position_jumps(frame, x, y, same, NGSIM_FRAME_RATE_HZ, MAX_SPEED_M_S / FT_TO_M, JUMP_SLACK_FT)
    new = np.zeros(vid.shape[0], dtype=bool)
    new[1:] = (same & (np.diff(frame) > 1)) | jump
    reused = int(np.count_nonzero(new))
    if reused == 0:
        return values, 0
    top = int(values["Vehicle_ID"].max())
    new_id = split_track_ids(vid, same, new, top)
    first = src.where(int(values.index[order[int(np.flatnonzero(new)[0])]]))
    warnings.warn(
        f"{src.path}: {reused} Vehicle_IDs reused for another vehicle (a frame gap, or a position "
        f"jump faster than {MAX_SPEED_M_S:g} m/s; first at {first}): split into separate tracks "
        f"with the new ids {top + 1}..{top + reused}",
        PlausibilityWarning,
        stacklevel=3,
    )
    out = values.copy()
    out.iloc[order, out.columns.get_loc("Vehicle_ID")] = new_id
    return out, reused


def _warn_units(path: Path, values: pd.DataFrame) -> None:
    length, speed = float(values["v_Length"].median()), float(values["v_Vel"].abs().median())
    if length < METRIC_LENGTH_FT:
        warnings.warn(
            f"{path}: median v_Length is {length:.2f} and median |v_Vel| is {speed:.2f}; NGSIM is in feet "
            f"(cars are about 15 ft long), so this file looks like metres. It is read as feet.",
            UnitsWarning,
            stacklevel=3,
        )


def _tracks(values: pd.DataFrame) -> pd.DataFrame:
    """The canonical table: Local_X is already lateral from the left edge; Local_Y is the front."""
    length = values["v_Length"]
    tracks = pd.DataFrame(
        {
            "vehicle_id": values["Vehicle_ID"],
            "frame": values["Frame_ID"],
            "x": values["Local_X"] * FT_TO_M,
            "y": (values["Local_Y"] - length / 2.0) * FT_TO_M,
            "speed": values["v_Vel"] * FT_TO_M,
            "accel": values["v_Acc"] * FT_TO_M,
            "lane": values["Lane_ID"],
            "vclass": values["v_Class"],
            "length": length * FT_TO_M,
            "width": values["v_Width"] * FT_TO_M,
        }
    )
    return canonical_tracks(tracks)
