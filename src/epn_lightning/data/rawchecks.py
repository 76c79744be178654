"""Checks on a raw table once parsed (data/rawio.py `read_table`): numeric columns, required
columns and values, repeated rows and frame order. Each raises `DataFormatError` at the first
offending row, naming its line and column (`TextSource.error`)."""

from collections.abc import Collection, Sequence

import numpy as np
import pandas as pd

from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.rawio import FLOAT32_MAX, TextSource


def numeric_columns(
    src: TextSource, frame: pd.DataFrame, columns: Sequence[str], integer: Collection[str] = ()
) -> pd.DataFrame:
    """`columns` of `frame` as float64 finite in float32 (int64 for `integer`); raise at the
    first bad cell."""
    out: dict[str, np.ndarray] = {}
    for name in columns:
        col = frame[name]
        if pd.api.types.is_integer_dtype(col.dtype):  # pandas parsed every cell as an integer
            out[name] = col.to_numpy(dtype=np.int64 if name in integer else np.float64)
            continue
        values = pd.to_numeric(col, errors="coerce").to_numpy(dtype=np.float64)
        checks = [
            (np.isnan(values) & col.notna().to_numpy(), "a number"),
            (~np.isfinite(values), "a finite number"),
            (np.abs(values) > FLOAT32_MAX, f"a number finite in float32 (|x| <= {FLOAT32_MAX:.3g})"),
        ]
        if name in integer:
            checks.append((values != np.round(values), "an integer"))
        for bad, expected in checks:
            hits = np.flatnonzero(bad)
            if hits.size:
                row = int(frame.index[hits[0]])
                raise src.error(row, name, expected, found=src.token(row, frame.columns.get_loc(name)))
        out[name] = values.astype(np.int64) if name in integer else values
    return pd.DataFrame(out, index=frame.index)


def require(src: TextSource, frame: pd.DataFrame, ok: np.ndarray, column: str, expected: str) -> None:
    """Raise at the first row of `frame` where `ok` is False, showing the column's value."""
    bad = np.flatnonzero(~np.asarray(ok, dtype=bool))
    if bad.size:
        k = int(bad[0])
        row = int(frame.index[k])
        raise src.error(row, column, expected, found=str(frame[column].iloc[k]))


def require_columns(src: TextSource, frame: pd.DataFrame, required: Sequence[str], what: str) -> None:
    """Raise naming the first column of `required` missing from the header (line 1)."""
    missing = [c for c in required if c not in frame.columns]
    if missing:
        line = int(src.content_lines()[0]) + 1
        raise DataFormatError(
            src.path,
            f"a column named {missing[0]!r} in the header of {what} (required: {', '.join(required)})",
            line=line,
            column=missing[0],
            found="header " + ",".join(map(str, frame.columns)),
        )


def drop_identical_duplicates(
    src: TextSource, frame: pd.DataFrame, vehicle: str, time: str, compared: Sequence[str]
) -> pd.DataFrame:
    """Drop repeated (vehicle, time) rows whose `compared` values repeat exactly; raise otherwise."""
    key_dup = frame.duplicated([vehicle, time], keep="first").to_numpy()
    if not key_dup.any():
        return frame
    exact = frame.duplicated(list(compared), keep="first").to_numpy()
    conflict = np.flatnonzero(key_dup & ~exact)
    if conflict.size:
        k = int(conflict[0])
        vid, t = frame[vehicle].to_numpy()[k], frame[time].to_numpy()[k]
        j = int(np.flatnonzero((frame[vehicle].to_numpy() == vid) & (frame[time].to_numpy() == t))[0])
        column = next(c for c in compared if frame[c].iloc[j] != frame[c].iloc[k])
        raise src.error(
            int(frame.index[k]),
            column,
            f"either a unique ({vehicle}, {time}) or an exact repeat of "
            f"{src.where(int(frame.index[j]))} "
            f"(vehicle {vid}, {time} {t}, {column} = {frame[column].iloc[j]})",
            found=str(frame[column].iloc[k]),
        )
    return frame.loc[~key_dup]


def check_frame_order(src: TextSource, frame: pd.DataFrame, vehicle: str, time: str) -> None:
    """Raise where a vehicle's frames go backwards in file order."""
    vid = frame[vehicle].to_numpy()
    order = np.argsort(vid, kind="stable")  # (R,) rows grouped by vehicle, file order kept inside
    t = frame[time].to_numpy()[order]
    back = np.flatnonzero((vid[order][1:] == vid[order][:-1]) & (t[1:] <= t[:-1]))
    if back.size == 0:
        return
    k = back[np.argmin(order[back + 1])]  # the offending row that comes first in the file
    row, prev = int(frame.index[order[k + 1]]), int(frame.index[order[k]])
    raise src.error(
        row,
        time,
        f"the frames of vehicle {vid[order][k]} increasing through the file "
        f"({src.where(prev)} already has {time} {t[k]})",
        found=str(t[k + 1]),
    )
