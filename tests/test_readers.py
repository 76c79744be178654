"""NGSIM and highD readers on tiny hand-made files; expected values computed by hand."""

import gzip
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from epn_lightning.data.errors import DataFormatError, SkippedFileWarning, UnitsWarning
from epn_lightning.data.highd import highd_raw_files, read_highd, read_highd_recording
from epn_lightning.data.ngsim import ngsim_raw_files, read_ngsim, read_ngsim_file
from epn_lightning.data.schema import TRACK_COLUMNS

NGSIM_HEADER = (
    "Vehicle_ID Frame_ID Total_Frames Global_Time Local_X Local_Y Global_X Global_Y v_Length v_Width "
    "v_Class v_Vel v_Acc Lane_ID Preceding Following Space_Headway Time_Headway"
).split()


def ngsim_row(vid: int, frame: int, **kw: float) -> dict[str, float]:
    """One NGSIM row (feet), defaults for everything not given."""
    row: dict[str, float] = dict(zip(NGSIM_HEADER, [0.0] * 18, strict=True))
    row.update(
        Vehicle_ID=vid,
        Frame_ID=frame,
        Total_Frames=10,
        Global_Time=1113433136100 + 100 * frame,
        Local_X=12.0,
        Local_Y=100.0 + frame,
        v_Length=16.0,
        v_Width=6.0,
        v_Class=2,
        v_Vel=50.0,
        v_Acc=0.0,
        Lane_ID=2,
        Time_Headway=9999.99,
    )
    row.update(kw)
    return row


def ngsim_text(rows: list[dict[str, float]], newline: str = "\n") -> str:
    ints = {
        "Vehicle_ID",
        "Frame_ID",
        "Total_Frames",
        "Global_Time",
        "v_Class",
        "Lane_ID",
        "Preceding",
        "Following",
    }
    lines = ["  ".join(str(int(r[c])) if c in ints else f"{r[c]:.3f}" for c in NGSIM_HEADER) for r in rows]
    return newline.join(lines) + newline


def write(path: Path, text: str, gz: bool = False) -> Path:
    data = text.encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gzip.compress(data) if gz else data)
    return path


# ----------------------------------------------------------------------------------- NGSIM


def test_ngsim_feet_to_metres_and_front_bumper_to_centre(tmp_path: Path) -> None:
    rows = [ngsim_row(7, 3, Local_X=12.0, Local_Y=100.0, v_Length=16.0, v_Width=6.0, v_Vel=50.0, v_Acc=-2.0)]
    path = write(tmp_path / "trajectories-0750am-0805am.txt", ngsim_text(rows))
    (rec,) = read_ngsim_file(path)
    assert rec.name == "trajectories-0750am-0805am"
    assert rec.frame_rate == 10.0
    t = rec.tracks.iloc[0]
    assert t["vehicle_id"] == 7 and t["frame"] == 3
    assert t["y"] == pytest.approx(28.0416)  # (100 - 16/2) ft = 92 ft
    assert t["x"] == pytest.approx(3.6576)  # 12 ft
    assert t["speed"] == pytest.approx(15.24)  # 50 ft/s
    assert t["accel"] == pytest.approx(-0.6096)  # -2 ft/s²
    assert t["length"] == pytest.approx(4.8768)  # 16 ft
    assert t["width"] == pytest.approx(1.8288)  # 6 ft
    assert t["lane"] == 2 and t["vclass"] == 2
    assert list(rec.tracks.columns) == list(TRACK_COLUMNS)
    assert rec.tracks.dtypes.astype(str).to_dict() == TRACK_COLUMNS


def test_ngsim_lanes_classes_and_sorting(tmp_path: Path) -> None:
    rows = [
        ngsim_row(5, 10, Lane_ID=1, v_Class=3),
        ngsim_row(5, 11, Lane_ID=1, v_Class=3),
        ngsim_row(2, 4, Lane_ID=6, v_Class=1),
        ngsim_row(5, 12, Lane_ID=2, v_Class=3),
    ]
    (rec,) = read_ngsim_file(write(tmp_path / "a.txt", ngsim_text(rows)))
    t = rec.tracks
    assert t["vehicle_id"].tolist() == [2, 5, 5, 5]
    assert t["frame"].tolist() == [4, 10, 11, 12]
    assert t["lane"].tolist() == [6, 1, 1, 2]  # Lane_ID kept: 1 = leftmost
    assert t["vclass"].tolist() == [1, 3, 3, 3]


def test_ngsim_identical_duplicates_dropped(tmp_path: Path) -> None:
    rows = [ngsim_row(1, 1), ngsim_row(1, 2), ngsim_row(1, 2), ngsim_row(1, 3)]
    (rec,) = read_ngsim_file(write(tmp_path / "a.txt", ngsim_text(rows)))
    assert rec.tracks["frame"].tolist() == [1, 2, 3]


@pytest.mark.parametrize(("newline", "gz"), [("\r\n", False), ("\n", True), ("\r\n", True)])
def test_ngsim_gz_and_crlf_read_as_plain(tmp_path: Path, newline: str, gz: bool) -> None:
    rows = [ngsim_row(1, f, Local_X=10.0 + f) for f in range(1, 4)] + [ngsim_row(2, 2)]
    (plain,) = read_ngsim_file(write(tmp_path / "r.txt", ngsim_text(rows)))
    other = write(tmp_path / ("s.txt.gz" if gz else "s.txt"), ngsim_text(rows, newline), gz=gz)
    (rec,) = read_ngsim_file(other)
    assert rec.name == "s"
    pd.testing.assert_frame_equal(rec.tracks, plain.tracks)


def test_ngsim_blank_lines_and_header_line_tolerated(tmp_path: Path) -> None:
    rows = [ngsim_row(1, 1), ngsim_row(1, 2)]
    text = " ".join(NGSIM_HEADER) + "\n\n" + ngsim_text(rows) + "\n"
    (rec,) = read_ngsim_file(write(tmp_path / "h.txt", text))
    assert rec.tracks["frame"].tolist() == [1, 2]


def portal_csv(rows: list[dict[str, float]], locations: list[str]) -> str:
    """Portal layout: lower-case v_length, extra (empty) columns, Location last."""
    names = [*NGSIM_HEADER[:14], "O_Zone", "D_Zone", "Int_ID", "Section_ID", "Direction", "Movement"]
    names += [*NGSIM_HEADER[14:], "Location"]
    header = ",".join(n.replace("v_Length", "v_length") for n in names)
    lines = [header]
    for row, loc in zip(rows, locations, strict=True):
        values = [str(row[n]) if n in row else "" for n in names[:-1]]
        lines.append(",".join(values) + "," + loc)
    return "\n".join(lines) + "\n"


def test_portal_csv_splits_by_location_and_time_gap(tmp_path: Path) -> None:
    t0 = 1113433136100
    hour = 3_600_000
    rows = [
        ngsim_row(3, 2, Global_Time=t0 + 100),  # us-101, period 1 (unordered in the file)
        ngsim_row(3, 1, Global_Time=t0),
        ngsim_row(3, 1, Global_Time=t0 + hour),  # us-101, period 2: same id and frame again
        ngsim_row(4, 2, Global_Time=t0 + hour + 100),
        ngsim_row(9, 5, Global_Time=t0 + 500),  # i-80
    ]
    text = "\ufeff" + portal_csv(rows, ["us-101", "us-101", "us-101", "us-101", "i-80"])  # with a BOM
    path = write(tmp_path / "portal.csv", text)
    recs = read_ngsim_file(path)
    assert [r.name for r in recs] == ["i-80_1113433136600", f"us-101_{t0}", f"us-101_{t0 + hour}"]
    assert recs[1].tracks["vehicle_id"].tolist() == [3, 3]
    assert recs[1].tracks["frame"].tolist() == [1, 2]
    assert recs[2].tracks["vehicle_id"].tolist() == [3, 4]
    assert recs[0].tracks["y"].iloc[0] == pytest.approx(29.5656)  # (105 - 8) ft
    assert all(r.frame_rate == 10.0 for r in recs)


def test_portal_csv_two_recordings(tmp_path: Path) -> None:
    t0 = 1118846979700
    rows = [ngsim_row(1, f, Global_Time=t0 + 100 * f) for f in range(3)]
    rows += [ngsim_row(1, f, Global_Time=t0 + 61_000 + 100 * f) for f in range(2)]  # gap of 60.8 s
    path = write(tmp_path / "p.csv.gz", portal_csv(rows, ["i-80"] * 5), gz=True)
    recs = read_ngsim_file(path)
    assert [r.name for r in recs] == [f"i-80_{t0}", f"i-80_{t0 + 61_000}"]
    assert [len(r.tracks) for r in recs] == [3, 2]


def test_portal_csv_back_to_back_periods_with_overlapping_times(tmp_path: Path) -> None:
    e1 = 1118846979000  # time of frame 0 of period 1; period 2 starts 15 min later
    e2 = e1 + 900_000
    rows = [ngsim_row(1, f, Global_Time=e1 + 100 * f) for f in (1, 2, 3)]
    rows += [ngsim_row(5, f, Global_Time=e1 + 100 * f) for f in (9001, 9002)]  # still in period 1
    rows += [ngsim_row(1, f, Global_Time=e2 + 100 * f) for f in (1, 2)]  # same id, period 2
    path = write(tmp_path / "p.csv", portal_csv(rows, ["us-101"] * 7))
    first, second = read_ngsim_file(path)
    assert (first.name, second.name) == (f"us-101_{e1 + 100}", f"us-101_{e2 + 100}")
    assert first.tracks["vehicle_id"].tolist() == [1, 1, 1, 5, 5]
    assert second.tracks["frame"].tolist() == [1, 2]


def test_ngsim_units_warning_names_file(tmp_path: Path) -> None:
    rows = [ngsim_row(1, f, v_Length=4.5, v_Width=1.8, v_Vel=12.0) for f in range(1, 4)]
    path = write(tmp_path / "metres.txt", ngsim_text(rows))
    with pytest.warns(UnitsWarning, match="metres.txt"):
        read_ngsim_file(path)


def test_ngsim_no_units_warning_for_feet(tmp_path: Path) -> None:
    path = write(tmp_path / "feet.txt", ngsim_text([ngsim_row(1, 1), ngsim_row(1, 2)]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_ngsim_file(path)


def test_ngsim_file_listing_and_directory_read(tmp_path: Path) -> None:
    write(tmp_path / "b.txt", ngsim_text([ngsim_row(1, 1)]))
    write(tmp_path / "sub" / "a.txt.gz", ngsim_text([ngsim_row(2, 1)]), gz=True)
    write(tmp_path / "notes.pdf", "x")
    with pytest.warns(SkippedFileWarning, match="notes.pdf: skipped"):
        files = ngsim_raw_files(tmp_path)
    assert [p.relative_to(tmp_path).as_posix() for p in files] == ["b.txt", "sub/a.txt.gz"]
    assert ngsim_raw_files(tmp_path / "b.txt") == [tmp_path / "b.txt"]
    with pytest.warns(SkippedFileWarning):
        recs = read_ngsim(tmp_path)
    assert sorted(r.name for r in recs) == ["a", "b"]


def test_ngsim_directory_with_readme_and_provenance(tmp_path: Path) -> None:
    write(tmp_path / "trajectories-0750am-0805am.txt", ngsim_text([ngsim_row(1, 1), ngsim_row(1, 2)]))
    write(tmp_path / "README.txt", "US-101 trajectories\nsee the data dictionary\n")
    write(tmp_path / "PROVENANCE.txt", "downloaded from data.transportation.gov 2024-03-01\n")
    with pytest.warns(SkippedFileWarning) as caught:
        recs = read_ngsim(tmp_path)
    assert [r.name for r in recs] == ["trajectories-0750am-0805am"]
    messages = sorted(str(w.message) for w in caught)
    assert len(messages) == 2
    assert messages[0].startswith(f"{tmp_path / 'PROVENANCE.txt'}: skipped, not an NGSIM trajectory file")
    assert (
        messages[1].startswith(f"{tmp_path / 'README.txt'}: skipped")
        and "'US-101 trajectories'" in messages[1]
    )


def test_ngsim_directory_without_trajectories_names_what_it_holds(tmp_path: Path) -> None:
    write(tmp_path / "README.txt", "nothing here yet\n")
    with pytest.warns(SkippedFileWarning), pytest.raises(DataFormatError) as err:
        read_ngsim(tmp_path)
    assert str(err.value).startswith(f"{tmp_path}: expected NGSIM trajectory files")
    assert "README.txt (first line 'nothing here yet')" in str(err.value)


# ----------------------------------------------------------------------------------- highD

TRACKS_HEADER = (
    "frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,"
    "backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,"
    "leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId"
)


def track_line(
    frame: int, vid: int, x: float, y: float, w: float, h: float, vel: tuple, acc: tuple, lane: int
) -> str:
    return ",".join(map(str, [frame, vid, x, y, w, h, *vel, *acc, *([0] * 14), lane]))


def write_highd(
    folder: Path, tracks: list[str], meta: list[str], frame_rate: str = "25", gz: bool = False
) -> None:
    """Recording 01: upper markings 1;5;9 (laneIds 2, 3), lower 13;17;21 (laneIds 5, 6)."""
    ext = ".csv.gz" if gz else ".csv"
    write(folder / f"01_tracks{ext}", "\n".join([TRACKS_HEADER, *tracks]) + "\n", gz=gz)
    meta_header = "id,width,height,initialFrame,finalFrame,numFrames,class,drivingDirection,traveledDistance"
    write(folder / f"01_tracksMeta{ext}", "\n".join([meta_header, *meta]) + "\n", gz=gz)
    rec = (
        "id,frameRate,locationId,speedLimit,month,weekDay,startTime,duration,totalDrivenDistance,"
        "totalDrivenTime,numVehicles,numCars,numTrucks,upperLaneMarkings,lowerLaneMarkings\n"
        f"1,{frame_rate},2,-1.00,09.2017,Tue,08:38,901.56,411.0,16.5,4,3,1,1.0;5.0;9.0,13.0;17.0;21.0\n"
    )
    write(folder / f"01_recordingMeta{ext}", rec, gz=gz)


HIGHD_TRACKS = [
    track_line(1, 1, 10.0, 14.0, 4.0, 2.0, (25.0, 0.0), (1.0, 0.0), 5),  # lower, top lower lane
    track_line(2, 1, 11.0, 14.0, 4.0, 2.0, (25.0, 0.0), (1.0, 0.0), 5),
    track_line(1, 2, 100.0, 6.0, 5.0, 2.0, (-25.0, 0.0), (-0.5, 0.0), 3),  # upper, lane next to median
    track_line(2, 2, 99.0, 6.0, 5.0, 2.0, (-25.0, 0.0), (-0.5, 0.0), 3),
    track_line(1, 3, 200.0, 2.0, 12.0, 2.5, (-3.0, 4.0), (-0.6, 0.8), 2),  # upper, top lane
    track_line(1, 4, 50.0, 18.0, 2.0, 1.0, (0.0, 0.0), (0.5, 0.1), 6),  # lower, bottom lane, stopped
]
HIGHD_META = [
    "1,4,2,1,2,2,Car,2,1",
    "2,5,2,1,2,2,car,1,1",
    "3,12,2.5,1,1,1,TRUCK,1,0",
    "4,2,1,1,1,1,Motorcycle,2,0",
]


def test_highd_box_centre_flip_lanes_and_kinematics(tmp_path: Path) -> None:
    write_highd(tmp_path, HIGHD_TRACKS, HIGHD_META)
    upper, lower = read_highd_recording(
        tmp_path / "01_tracks.csv", tmp_path / "01_tracksMeta.csv", tmp_path / "01_recordingMeta.csv"
    )
    assert (upper.name, lower.name) == ("01_upper", "01_lower")
    assert upper.frame_rate == lower.frame_rate == 25.0

    low = lower.tracks
    assert low["vehicle_id"].tolist() == [1, 1, 4]
    # vehicle 1: centre (12, 15) in the image -> y = 12, x = 15 - 13 (top lower marking)
    np.testing.assert_allclose(low["y"], [12.0, 13.0, 51.0])
    np.testing.assert_allclose(low["x"], [2.0, 2.0, 5.5])  # vehicle 4: centre y 18.5
    assert low["lane"].tolist() == [1, 1, 2]  # laneId 5 (top, next to the median) is leftmost
    np.testing.assert_allclose(low["speed"], [25.0, 25.0, 0.0])
    np.testing.assert_allclose(low["accel"], [1.0, 1.0, 0.0])  # stopped -> 0
    assert low["vclass"].tolist() == [2, 2, 1]
    np.testing.assert_allclose(low["length"], [4.0, 4.0, 2.0])
    np.testing.assert_allclose(low["width"], [2.0, 2.0, 1.0])

    up = upper.tracks
    assert up["vehicle_id"].tolist() == [2, 2, 3]
    # vehicle 2: centre (102.5, 7) -> y = -102.5, x = 9 (bottom upper marking) - 7
    np.testing.assert_allclose(up["y"], [-102.5, -101.5, -206.0])
    np.testing.assert_allclose(up["x"], [2.0, 2.0, 5.75])  # vehicle 3: centre y 3.25
    assert up["lane"].tolist() == [1, 1, 2]  # laneId 3 (bottom, next to the median) is leftmost
    np.testing.assert_allclose(up["speed"], [25.0, 25.0, 5.0])
    # along travel: (-25 * -0.5) / 25 = 0.5 ; (-3 * -0.6 + 4 * 0.8) / 5 = 1.0
    np.testing.assert_allclose(up["accel"], [0.5, 0.5, 1.0])
    assert up["vclass"].tolist() == [2, 2, 3]
    np.testing.assert_allclose(up["length"], [5.0, 5.0, 12.0])


def test_highd_travel_is_plus_y_and_right_is_plus_x_in_both_directions(tmp_path: Path) -> None:
    write_highd(tmp_path, HIGHD_TRACKS, HIGHD_META)
    upper, lower = read_highd(tmp_path)
    for rec in (upper, lower):
        v = rec.tracks[rec.tracks["vehicle_id"].isin([1, 2])]
        assert np.diff(v["y"].to_numpy()).item() == pytest.approx(1.0)  # moved 1 m along travel
        # lane 2 lies to the right of lane 1: larger x
        t = rec.tracks
        assert t.loc[t["lane"] == 2, "x"].min() > t.loc[t["lane"] == 1, "x"].max()


def test_highd_gz_and_file_listing(tmp_path: Path) -> None:
    write_highd(tmp_path / "plain", HIGHD_TRACKS, HIGHD_META)
    write_highd(tmp_path / "gz", HIGHD_TRACKS, HIGHD_META, gz=True)
    files = highd_raw_files(tmp_path / "gz")
    assert [p.name for p in files] == ["01_recordingMeta.csv.gz", "01_tracks.csv.gz", "01_tracksMeta.csv.gz"]
    assert highd_raw_files(tmp_path / "plain" / "01_tracks.csv") == sorted(
        highd_raw_files(tmp_path / "plain")
    )
    for a, b in zip(read_highd(tmp_path / "plain"), read_highd(tmp_path / "gz"), strict=True):
        assert a.name == b.name
        pd.testing.assert_frame_equal(a.tracks, b.tracks)


def test_highd_directory_skips_readme_and_incomplete_recordings(tmp_path: Path) -> None:
    write_highd(tmp_path, HIGHD_TRACKS, HIGHD_META)
    write(tmp_path / "Readme.txt", "highD release notes\n")
    write(tmp_path / "02_tracks.csv", TRACKS_HEADER + "\n")
    with pytest.warns(SkippedFileWarning) as caught:
        recs = read_highd(tmp_path)
    assert [r.name for r in recs] == ["01_upper", "01_lower"]
    messages = sorted(str(w.message) for w in caught)
    assert messages == [
        f"{tmp_path / '02_tracks.csv'}: skipped, recording 02 lacks its companion 02_tracksMeta.csv"
        " (or .csv.gz)",
        f"{tmp_path / 'Readme.txt'}: skipped, not named XX_tracks.csv, XX_tracksMeta.csv"
        " or XX_recordingMeta.csv",
    ]
    (tmp_path / "01_tracksMeta.csv").unlink()
    with pytest.warns(SkippedFileWarning), pytest.raises(DataFormatError) as err:
        read_highd(tmp_path)
    assert "01_tracks.csv (recording 01 lacks its companion 01_tracksMeta.csv" in str(err.value)
