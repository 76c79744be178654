"""Per-vehicle kinematics and downsampling of a canonical track table.

`kinematics: raw` keeps the reader's speed/accel. `smoothed` applies a Savitzky-Golay filter to
x and y of every vehicle at the raw frame rate (vectorised over all vehicles at once), then
speed = |d(x, y)/dt| and accel = d(speed)/dt. Rows are then downsampled to the sample rate by
keeping the frames with `frame % step == 0` (one phase per recording, shared by all vehicles).
"""

import numpy as np
import pandas as pd
from scipy.signal import savgol_coeffs, savgol_filter

from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.errors import DataFormatError


def is_frame_rate_multiple(frame_rate: float, sample_rate_hz: float) -> bool:
    """True when `frame_rate` is a positive integer multiple of `sample_rate_hz`."""
    ratio = frame_rate / sample_rate_hz
    return round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-6


def frame_rate_expectation(sample_rate_hz: float) -> str:
    """What a recording's frame rate must be for the configured sample rate."""
    return (
        f"a frame rate (Hz) that is an integer multiple of data.preprocess.sample_rate_hz {sample_rate_hz:g}"
    )


def downsample_step(frame_rate: float, sample_rate_hz: float, source: str = "a recording") -> int:
    """Raw frames per sample step (NGSIM 10 Hz -> 2, highD 25 Hz -> 5); `source` names the
    recording's file in the error raised for a frame rate that is not a multiple."""
    if not is_frame_rate_multiple(frame_rate, sample_rate_hz):
        raise DataFormatError(source, frame_rate_expectation(sample_rate_hz), found=f"{frame_rate:g} Hz")
    return int(round(frame_rate / sample_rate_hz))


def segment_bounds(vehicle: np.ndarray, frame: np.ndarray, step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Start and (exclusive) end rows of runs of one vehicle with frames `step` apart.

    Rows must be sorted by (vehicle, frame). A gap in a vehicle's frames starts a new run.
    """
    n = vehicle.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    brk = np.ones(n, dtype=bool)
    brk[1:] = (vehicle[1:] != vehicle[:-1]) | (frame[1:] - frame[:-1] != step)
    starts = np.flatnonzero(brk)
    ends = np.append(starts[1:], n)
    return starts, ends


def savgol_segments(
    values: np.ndarray, starts: np.ndarray, ends: np.ndarray, window: int, order: int
) -> np.ndarray:
    """Savitzky-Golay filter (mode 'interp') applied to each run [start, end) of `values` (n,).

    Runs shorter than `window` are returned unchanged.
    """
    if window % 2 == 0 or window <= order:
        raise ValueError(f"savgol_window must be odd and > savgol_order, got {window}, {order}")
    half = window // 2
    values = np.asarray(values, dtype=np.float64)
    out = values.copy()
    lengths = ends - starts
    long_run = lengths >= window
    run_of_row = np.repeat(np.arange(starts.shape[0]), lengths)
    start_row = starts[run_of_row]
    end_row = ends[run_of_row]
    idx = np.arange(values.shape[0])
    interior = long_run[run_of_row] & (idx - half >= start_row) & (idx + half < end_row)
    conv = np.convolve(values, savgol_coeffs(window, order), mode="same")
    out[interior] = conv[interior]
    ls, le = starts[long_run], ends[long_run]
    if ls.size:
        edge = savgol_filter(np.eye(window), window, order, axis=0, mode="interp")  # (W, W)
        offsets = np.arange(window)
        head = values[ls[:, None] + offsets[None, :]]  # (runs, W)
        tail = values[(le - window)[:, None] + offsets[None, :]]  # (runs, W)
        out[ls[:, None] + np.arange(half)[None, :]] = head @ edge[:half].T
        tail_rows = (le - window)[:, None] + np.arange(half + 1, window)[None, :]
        out[tail_rows] = tail @ edge[half + 1 :].T
    return out


def run_derivative(
    values: np.ndarray, time: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Central differences within each run (one-sided at its ends); (n,) values and (n,) defined."""
    lengths = ends - starts
    run_of_row = np.repeat(np.arange(starts.shape[0]), lengths)
    idx = np.arange(values.shape[0])
    prev = np.maximum(idx - 1, starts[run_of_row])
    nxt = np.minimum(idx + 1, ends[run_of_row] - 1)
    dt = time[nxt] - time[prev]
    defined = dt > 0
    deriv = np.zeros_like(values, dtype=np.float64)
    deriv[defined] = (values[nxt] - values[prev])[defined] / dt[defined]
    return deriv, defined


def smoothed_kinematics(
    tracks: pd.DataFrame, frame_rate: float, window: int, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, speed, accel) at the raw rate from Savitzky-Golay smoothed positions."""
    vehicle = tracks["vehicle_id"].to_numpy()
    frame = tracks["frame"].to_numpy()
    starts, ends = segment_bounds(vehicle, frame)
    x = savgol_segments(tracks["x"].to_numpy(), starts, ends, window, order)
    y = savgol_segments(tracks["y"].to_numpy(), starts, ends, window, order)
    time = frame / frame_rate
    vx, ok = run_derivative(x, time, starts, ends)
    vy, _ = run_derivative(y, time, starts, ends)
    speed = np.where(ok, np.hypot(vx, vy), tracks["speed"].to_numpy())
    accel, ok_a = run_derivative(speed, time, starts, ends)
    accel = np.where(ok_a, accel, tracks["accel"].to_numpy())
    return x, y, speed, accel


def downsampled_rows(
    tracks: pd.DataFrame, frame_rate: float, cfg: PreprocessConfig, source: str = "a recording"
) -> dict[str, np.ndarray]:
    """Kinematics per `cfg.kinematics`, then the rows at the sample rate, sorted (vehicle, frame).

    Returns arrays vehicle, frame, x, y, speed, accel, lane (all (R,)).
    """
    if cfg.kinematics == "smoothed":
        x, y, speed, accel = smoothed_kinematics(tracks, frame_rate, cfg.savgol_window, cfg.savgol_order)
    elif cfg.kinematics == "raw":
        x, y = tracks["x"].to_numpy(), tracks["y"].to_numpy()
        speed, accel = tracks["speed"].to_numpy(), tracks["accel"].to_numpy()
    else:
        raise ValueError(f"kinematics must be 'raw' or 'smoothed', got {cfg.kinematics!r}")
    step = downsample_step(frame_rate, cfg.sample_rate_hz, source)
    frame = tracks["frame"].to_numpy()
    keep = frame % step == 0
    return {
        "vehicle": tracks["vehicle_id"].to_numpy()[keep],
        "frame": frame[keep],
        "x": np.asarray(x)[keep],
        "y": np.asarray(y)[keep],
        "speed": np.asarray(speed)[keep],
        "accel": np.asarray(accel)[keep],
        "lane": tracks["lane"].to_numpy()[keep],
    }
