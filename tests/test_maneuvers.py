import numpy as np

from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.maneuvers import (
    MANEUVER_NAMES,
    lateral_labels,
    longitudinal_labels,
    maneuver_class,
)
from epn_lightning.data.samples import build_arrays
from epn_lightning.testing import scene_recording

ROWS = np.arange(60)
START, END = np.zeros(60, np.int64), np.full(60, 59)


def test_right_lane_change() -> None:
    # lane 2 for rows 0..29, lane 3 from row 30; window 20 steps:
    # rows 10..29 see the change ahead, rows 30..49 behind
    lane = np.where(ROWS < 30, 2, 3)
    labels = lateral_labels(ROWS, lane, START, END, 20)
    expected = np.where((ROWS >= 10) & (ROWS <= 49), 2, 0)
    np.testing.assert_array_equal(labels, expected)


def test_left_lane_change() -> None:
    lane = np.where(ROWS < 30, 2, 1)
    labels = lateral_labels(ROWS, lane, START, END, 20)
    np.testing.assert_array_equal(labels, np.where((ROWS >= 10) & (ROWS <= 49), 1, 0))


def test_lateral_window_is_clipped_to_the_track() -> None:
    # two tracks: rows 0..9 (lane 1 -> 2 at row 5), rows 10..59 (lane 2): no leak across tracks
    lane = np.where(ROWS < 5, 1, 2)
    start = np.where(ROWS < 10, 0, 10)
    end = np.where(ROWS < 10, 9, 59)
    labels = lateral_labels(ROWS, lane, start, end, 20)
    np.testing.assert_array_equal(labels, np.where(ROWS < 10, 2, 0))


def test_braking() -> None:
    # 20 m/s for rows 0..39, 10 m/s after; past = rows t-14..t, future = rows t+1..t+25.
    # t <= 39: future mean (20a + 10(25-a))/25 with a = 39 - t future rows at 20: brake iff a < 15 -> t >= 25.
    # t >= 40: past mean (20b + 10(15-b))/15 with b = 54 - t: brake iff past > 12.5 -> b >= 4 -> t <= 50.
    rows = np.arange(100)
    speed = np.where(rows < 40, 20.0, 10.0)
    labels = longitudinal_labels(rows, speed, np.zeros(100, np.int64), np.full(100, 99), 15, 25, 0.8)
    t = np.arange(14, 75)
    np.testing.assert_array_equal(labels[t], ((t >= 25) & (t <= 50)).astype(int))


def test_class_index_and_names() -> None:
    assert maneuver_class(np.array([0, 1, 2, 2]), np.array([1, 0, 0, 1])).tolist() == [1, 2, 4, 5]
    assert MANEUVER_NAMES == (
        "keep-normal",
        "keep-brake",
        "left-normal",
        "left-brake",
        "right-normal",
        "right-brake",
    )


def test_labels_in_built_samples() -> None:
    # vehicle 2 moves from lane 2 to lane 1 (left) at raw frame 81; 5 Hz rows are frame 2k + 2,
    # so lane 1 from k = 40. Window 20 steps: left for k = 20..59 (frames 42..120), else keep
    rec = scene_recording([(1, 2, 0.0, 0.0), (2, 2, 0.0, 20.0)], 1, 200)
    tracks = rec.tracks.copy()
    tracks.loc[(tracks.vehicle_id == 2) & (tracks.frame >= 81), "lane"] = 1
    rec = type(rec)(rec.name, rec.frame_rate, tracks)
    arrays = build_arrays([rec], PreprocessConfig())
    tgt = arrays["smp_target"]
    veh, frame = arrays["row_vehicle"][tgt], arrays["row_frame"][tgt]
    lat = {int(f): int(lab) for f, lab in zip(frame[veh == 2], arrays["smp_lat"][veh == 2], strict=True)}
    assert [lat[f] for f in (30, 40, 42, 80, 120, 122, 150)] == [0, 0, 1, 1, 1, 0, 0]
    assert (arrays["smp_lon"] == 0).all()
