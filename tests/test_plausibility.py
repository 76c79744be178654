"""Plausibility checks on read: values the float32 cache cannot hold and physically impossible
values are refused with file, line and column; suspicious ones are warned about and counted."""

import json
from pathlib import Path

import numpy as np
import pytest

from epn_lightning.data.datamodule import HighDDataModule, NGSIMDataModule
from epn_lightning.data.errors import DataFormatError, PlausibilityWarning
from epn_lightning.data.highd import read_highd_recording
from epn_lightning.data.ngsim import read_ngsim_file
from epn_lightning.errors import EmptySplitError
from epn_lightning.prepare import prepare
from tests.test_bad_input import (
    GOOD_TRACKS,
    META,
    assert_message,
    ngsim_line,
    track,
    write_highd,
    write_ngsim,
)


@pytest.mark.parametrize(
    ("column", "token", "expected", "found"),
    [
        ("v_Vel", "1e40", "a number finite in float32 (|x| <= 3.4e+38)", "1e40"),
        ("Local_Y", "1e30", "|Local_Y| <= 3.281e+05 ft (physical bound)", "1e+30"),
        ("v_Vel", "400.0", "|v_Vel| <= 328.1 ft/s (physical bound)", "400.0"),
        ("Local_X", "-1000", "|Local_X| <= 328.1 ft (physical bound)", "-1000.0"),
        ("v_Acc", "120", "|v_Acc| <= 98.43 ft/s^2 (physical bound)", "120.0"),
    ],
)
def test_ngsim_impossible_values_are_refused(
    tmp_path: Path, column: str, token: str, expected: str, found: str
) -> None:
    lines = [ngsim_line(1, 1), ngsim_line(1, 2, **{column: token}), ngsim_line(1, 3)]
    path = write_ngsim(tmp_path, lines)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 2, f"column {column}", f"expected {expected}, found {found!r}")


def test_highd_impossible_speed_is_refused(tmp_path: Path) -> None:
    fast = track(2, 1).split(",")
    fast[6] = "150.0"  # xVelocity
    paths = write_highd(tmp_path, [track(1, 1), ",".join(fast), track(3, 1), track(1, 2, lane=3)])
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 3, "column xVelocity", "|xVelocity| <= 100 m", "150.0")


def test_ngsim_lane_zero_and_negative_speed_warn_and_count(tmp_path: Path) -> None:
    lines = [
        ngsim_line(1, 1),
        ngsim_line(1, 2, Lane_ID="0"),
        ngsim_line(1, 3, Lane_ID="-1", v_Vel="-2.0"),
        ngsim_line(2, 1, v_Vel="-1.0"),
    ]
    path = write_ngsim(tmp_path, lines)
    with pytest.warns(PlausibilityWarning) as caught:
        (rec,) = read_ngsim_file(path)
    messages = [str(w.message) for w in caught]
    assert f"{path}: 2 rows with Lane_ID <= 0 (lanes count from 1) (first at line 2)" in messages
    assert f"{path}: 2 rows with a negative v_Vel (first at line 3)" in messages
    assert rec.checks == {"lane_id_not_positive": 2, "negative_speed": 2, "reused_vehicle_ids": 0}


def test_ngsim_reused_vehicle_id_is_split_never_merged(tmp_path: Path) -> None:
    """Vehicle 7 drives frames 1-3, then the id returns at frame 20 (a gap) and, without a gap,
    400 ft away at frame 21 -> three vehicles; vehicle 8 is untouched."""
    lines = [ngsim_line(7, f, Local_Y=str(100.0 + 5 * f)) for f in (1, 2, 3)]
    lines += [ngsim_line(7, 20, Local_Y="900.0"), ngsim_line(7, 21, Local_Y="1300.0")]
    lines += [ngsim_line(8, f) for f in (1, 2)]
    path = write_ngsim(tmp_path, lines)
    with pytest.warns(PlausibilityWarning, match=r"2 Vehicle_IDs reused .*first at line 4.*new ids 9..10"):
        (rec,) = read_ngsim_file(path)
    ids = rec.tracks.groupby("vehicle_id")["frame"].apply(list).to_dict()
    assert ids == {7: [1, 2, 3], 8: [1, 2], 9: [20], 10: [21]}
    assert rec.checks["reused_vehicle_ids"] == 2


def test_highd_wrong_way_and_meta_disagreement_warn_and_count(tmp_path: Path) -> None:
    backwards = track(1, 2, lane=3)  # drivingDirection 1 (moving left) but xVelocity +25
    meta = META.replace("1,4,2,1,3,3,Car,2", "1,4,2,1,3,5,Car,2")  # numFrames 5, tracks have 3
    paths = write_highd(tmp_path, [*GOOD_TRACKS[:3], backwards], meta=meta)
    with pytest.warns(PlausibilityWarning) as caught:
        upper, lower = read_highd_recording(*paths)
    messages = " | ".join(str(w.message) for w in caught)
    assert f"{paths[0]}: 1 rows with xVelocity against the vehicle's drivingDirection" in messages
    assert f"{paths[1]}: 1 vehicles whose initialFrame / finalFrame / numFrames disagree" in messages
    assert "first at line 2: vehicle 1 has frames 1..3, 3 rows" in messages
    assert upper.checks == {
        "wrong_way_rows": 1,
        "wrong_way_vehicles": 1,
        "meta_disagreements": 0,
        "position_jumps": 0,
    }
    assert lower.checks == {
        "wrong_way_rows": 0,
        "wrong_way_vehicles": 0,
        "meta_disagreements": 1,
        "position_jumps": 0,
    }


def jumping_highd(tmp_path: Path) -> tuple[Path, Path, Path]:
    """Vehicle 1 (lower, 25 m/s) for frames 1-5 with 5,000 m added to its x at frame 3, and a
    10-frame gap to frame 15 (10 m: no jump); truck 2 (upper) for one frame."""
    rows = []
    for frame in (1, 2, 3, 4, 5, 15):
        row = track(frame, 1).split(",")
        row[2] = str(10.0 + frame + (5000.0 if frame == 3 else 0.0))
        rows.append(",".join(row))
    truck = track(1, 2, lane=3).replace(",25.0,", ",-25.0,")  # upper lanes move left
    meta = META.replace("1,4,2,1,3,3,Car,2", "1,4,2,1,15,6,Car,2")
    return write_highd(tmp_path, [*rows, truck], meta=meta)


def test_highd_position_jump_splits_the_track(tmp_path: Path) -> None:
    """The issue's reproduction: before, one track with a 5,006 m step in 0.04 s."""
    paths = jumping_highd(tmp_path)
    with pytest.warns(PlausibilityWarning) as caught:
        upper, lower = read_highd_recording(*paths)
    assert [str(w.message) for w in caught] == [
        f"{paths[0]}: 2 position jumps faster than 100 m/s within a vehicle's track (first at line 4): "
        "split into separate tracks with the new ids 3..4"
    ]
    ids = lower.tracks.groupby("vehicle_id")["frame"].apply(list).to_dict()
    assert ids == {1: [1, 2], 3: [3], 4: [4, 5, 15]}
    assert lower.checks["position_jumps"] == 2 and upper.checks["position_jumps"] == 0
    assert upper.tracks["vehicle_id"].tolist() == [2]


def test_prepare_summary_counts_highd_position_jumps(tmp_path: Path) -> None:
    (tmp_path / "raw").mkdir()
    jumping_highd(tmp_path / "raw")
    dm = HighDDataModule(root=str(tmp_path / "raw"), cache_dir=str(tmp_path / "cache"))
    with pytest.warns(PlausibilityWarning), pytest.raises(EmptySplitError):
        prepare(dm, show_progress=False)
    saved = json.loads((tmp_path / "cache" / "prepare_summary.json").read_text())
    assert saved["plausibility"]["position_jumps"] == 2


def test_prepare_summary_counts_the_warnings(tmp_path: Path) -> None:
    lines = [ngsim_line(1, f, Lane_ID="0" if f == 2 else "2") for f in range(1, 40)]
    (tmp_path / "raw").mkdir()
    raw = write_ngsim(tmp_path / "raw", lines)
    dm = NGSIMDataModule(root=str(raw.parent), cache_dir=str(tmp_path / "cache"))
    with pytest.warns(PlausibilityWarning), pytest.raises(EmptySplitError):
        prepare(dm, show_progress=False)  # one 4-s vehicle gives no sample; the summary is written first
    saved = json.loads((tmp_path / "cache" / "prepare_summary.json").read_text())
    assert saved["plausibility"] == {"lane_id_not_positive": 1, "negative_speed": 0, "reused_vehicle_ids": 0}


def test_bundled_samples_pass_every_check() -> None:
    for dm in (HighDDataModule(cache_dir="unused"), NGSIMDataModule(cache_dir="unused")):
        recordings = dm.read_recordings(dm.input_files())
        assert all(not any(r.checks.values()) for r in recordings)
        assert all(
            np.isfinite(r.tracks[["x", "y", "speed", "accel"]].to_numpy(np.float32)).all() for r in recordings
        )


def test_ngsim_lane_zero_on_every_row_is_refused(tmp_path: Path) -> None:
    """A few Lane_ID 0 rows are warned about (above); on every row the file has no lanes, and
    every sample would be a follower or leader without lane changes: refused, naming it."""
    path = write_ngsim(tmp_path, [ngsim_line(v, f, Lane_ID="0") for v in (1, 2) for f in range(1, 4)])
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 1, "column Lane_ID", "expected lane numbers from 1", "every one of its 6 rows")
    assert "no lanes" in (err.value.hint or "")
