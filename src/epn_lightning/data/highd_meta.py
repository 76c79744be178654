"""highD's metadata files, read for data/highd.py: `XX_recordingMeta.csv` (frame rate, lane
markings, recording id) and `XX_tracksMeta.csv` (class, drivingDirection and, when present, the
frame counts of each vehicle), and the vehicles whose frame counts disagree with the tracks."""

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning.data.errors import PlausibilityWarning
from epn_lightning.data.kinematics import frame_rate_expectation, is_frame_rate_multiple
from epn_lightning.data.rawchecks import numeric_columns, require, require_columns
from epn_lightning.data.rawio import TextSource, read_bytes, read_table
from epn_lightning.data.schema import VEHICLE_CLASSES

TRACKS_META_COLUMNS: tuple[str, ...] = ("id", "class", "drivingDirection")
RECORDING_META_COLUMNS: tuple[str, ...] = ("id", "frameRate", "upperLaneMarkings", "lowerLaneMarkings")
META_FRAME_COLUMNS: tuple[str, ...] = ("initialFrame", "finalFrame", "numFrames")
"""Optional tracksMeta columns compared with the tracks (a disagreement warns and is counted)."""
CLASS_CODES: dict[str, int] = {**VEHICLE_CLASSES, "bus": VEHICLE_CLASSES["truck"]}


def read_recording_meta(
    path: Path, sample_rate_hz: float | None = None
) -> tuple[float, np.ndarray, np.ndarray, int | None]:
    """frameRate (Hz), upper and lower lane-marking y positions (m, increasing), recording id."""
    src = TextSource(path, read_bytes(path), ",", True)
    frame = read_table(src, None, "a highD recordingMeta CSV").iloc[:1]
    require_columns(src, frame, RECORDING_META_COLUMNS, "a highD recordingMeta file")
    rate = numeric_columns(src, frame, ["frameRate"])
    require(src, rate, rate["frameRate"].to_numpy() > 0, "frameRate", "a positive frame rate (Hz)")
    if sample_rate_hz is not None:
        ok = is_frame_rate_multiple(float(rate["frameRate"].iloc[0]), sample_rate_hz)
        require(src, rate, np.array([ok]), "frameRate", frame_rate_expectation(sample_rate_hz))
    rec_id = pd.to_numeric(frame["id"], errors="coerce").iloc[0]
    rec = int(rec_id) if np.isfinite(rec_id) else None
    return (
        float(rate["frameRate"].iloc[0]),
        _markings(src, frame, "upperLaneMarkings"),
        _markings(src, frame, "lowerLaneMarkings"),
        rec,
    )


def _markings(src: TextSource, frame: pd.DataFrame, column: str) -> np.ndarray:
    text = str(frame[column].iloc[0]).strip()
    marks = pd.to_numeric(pd.Series(text.split(";")), errors="coerce").to_numpy(dtype=np.float64)
    if marks.size < 2 or not np.isfinite(marks).all() or (np.diff(marks) <= 0).any():
        raise src.error(
            0, column, "at least two increasing lane-marking positions (m) separated by ';'", found=text
        )
    return marks


def read_tracks_meta(path: Path) -> tuple[pd.DataFrame, TextSource]:
    """id, vclass (1 moto, 2 car, 3 truck), direction (1 upper, 2 lower) and those of
    initialFrame, finalFrame, numFrames the file has, per vehicle; and the file's source."""
    src = TextSource(path, read_bytes(path), ",", True)
    frame = read_table(src, None, "a highD tracksMeta CSV")
    require_columns(src, frame, TRACKS_META_COLUMNS, "a highD tracksMeta file")
    values = numeric_columns(src, frame, ["id", "drivingDirection"], integer={"id", "drivingDirection"})
    require(
        src,
        values,
        values["drivingDirection"].isin([1, 2]).to_numpy(),
        "drivingDirection",
        "1 (upper lanes, moving left) or 2 (lower lanes, moving right)",
    )
    require(src, values, ~values["id"].duplicated().to_numpy(), "id", "each vehicle id once")
    vclass = frame["class"].astype("string").str.strip().str.lower().map(CLASS_CODES)
    bad = np.flatnonzero(vclass.isna().to_numpy())
    if bad.size:
        row = int(bad[0])
        raise src.error(
            row,
            "class",
            "a class Car, Truck, Bus or Motorcycle",
            found=src.token(row, frame.columns.get_loc("class")),
        )
    frames = [c for c in META_FRAME_COLUMNS if c in frame.columns]
    counts = numeric_columns(src, frame, frames, integer=set(frames))
    out = pd.DataFrame(
        {
            "id": values["id"].to_numpy(),
            "vclass": vclass.to_numpy(dtype=np.int64),
            "direction": values["drivingDirection"].to_numpy(),
            **{c: counts[c].to_numpy() for c in frames},
        }
    )
    return out, src


def meta_disagreements(src: TextSource, meta: pd.DataFrame, values: pd.DataFrame) -> np.ndarray:
    """(V,) per tracksMeta vehicle: its initialFrame / finalFrame / numFrames (those present)
    differ from its rows in tracks; warned about once with the first such line."""
    rows = values.groupby("id")["frame"].agg(["min", "max", "size"]).reindex(meta["id"].to_numpy())
    bad = np.zeros(len(meta), dtype=bool)
    for column, stat in (("initialFrame", "min"), ("finalFrame", "max"), ("numFrames", "size")):
        if column in meta:
            bad |= meta[column].to_numpy() != rows[stat].fillna(0).to_numpy()
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        row = rows.iloc[k]
        warnings.warn(
            f"{src.path}: {int(bad.sum())} vehicles whose initialFrame / finalFrame / numFrames disagree "
            f"with the tracks file (first at {src.where(k)}: vehicle {meta['id'].iloc[k]} has frames "
            f"{row['min']:.0f}..{row['max']:.0f}, {row['size']:.0f} rows in the tracks)",
            PlausibilityWarning,
            stacklevel=3,
        )
    return bad
