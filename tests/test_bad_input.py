"""Malformed raw files: each stops with a message naming file, line, column and the expectation."""

import gzip
from pathlib import Path

import pytest

from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.highd import read_highd, read_highd_recording
from epn_lightning.data.ngsim import read_ngsim_file

# Vehicle_ID Frame_ID Total_Frames Global_Time Local_X Local_Y Global_X Global_Y v_Length v_Width
# v_Class v_Vel v_Acc Lane_ID Preceding Following Space_Headway Time_Headway
NGSIM_FIELDS = "{v} {f} 50 1113433136{f:03d} 12.0 100.0 0 0 16.0 6.0 2 50.0 0.0 2 0 0 0.0 9999.99"


NAMES = (
    "Vehicle_ID Frame_ID Total_Frames Global_Time Local_X Local_Y Global_X Global_Y v_Length v_Width "
    "v_Class v_Vel v_Acc Lane_ID Preceding Following Space_Headway Time_Headway"
).split()


def ngsim_line(v: int, f: int, **replace: str) -> str:
    """A valid 18-field line with named fields replaced by raw tokens."""
    tokens = NGSIM_FIELDS.format(v=v, f=f).split()
    for name, token in replace.items():
        tokens[NAMES.index(name)] = token
    return " ".join(tokens)


def write_ngsim(tmp_path: Path, lines: list[str], name: str = "traj.txt", newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes((newline.join(lines) + newline).encode())
    return path


def assert_message(
    err: pytest.ExceptionInfo[DataFormatError], path: Path, line: int | None, *parts: str
) -> None:
    message = str(err.value)
    assert path.name in message
    if line is not None:
        assert f"line {line}," in message or message.split(":")[0].endswith(f"line {line}")
        assert err.value.line == line
    for part in parts:
        assert part in message, (part, message)


def test_wrong_column_count_names_line_and_column(tmp_path: Path) -> None:
    lines = [ngsim_line(1, 1), ngsim_line(1, 2) + " 7.5", ngsim_line(1, 3)]
    path = write_ngsim(tmp_path, lines)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(
        err, path, 2, "column 19 (beyond the last column Time_Headway)", "expected 18 fields", "19 fields"
    )


def test_too_few_fields_in_the_middle_names_the_first_missing_column(tmp_path: Path) -> None:
    short = " ".join(ngsim_line(1, 2).split()[:12])
    path = write_ngsim(tmp_path, [ngsim_line(1, 1), "", short, ngsim_line(1, 3)], newline="\r\n")
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 3, "column v_Acc", "expected 18 fields", "12 fields")
    assert "truncated" not in str(err.value)


def test_truncated_last_line(tmp_path: Path) -> None:
    cut = ngsim_line(1, 3)[:40].rsplit(" ", 1)[0]
    n = len(cut.split())
    path = tmp_path / "traj.txt.gz"
    path.write_bytes(gzip.compress(("\n".join([ngsim_line(1, 1), ngsim_line(1, 2), cut])).encode()))
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 3, "truncated", f"column {NAMES[n]}", "expected 18 fields", f"{n} fields")


def test_truncated_gzip_stream(tmp_path: Path) -> None:
    path = tmp_path / "traj.txt.gz"
    path.write_bytes(gzip.compress(("\n".join(ngsim_line(1, f) for f in range(1, 200))).encode())[:-30])
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, None, "a complete gzip stream")


def test_non_numeric_token(tmp_path: Path) -> None:
    lines = [ngsim_line(1, 1), ngsim_line(1, 2), ngsim_line(1, 3, v_Vel="fast")]
    path = write_ngsim(tmp_path, lines)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 3, "column v_Vel", "expected a number", "'fast'")


@pytest.mark.parametrize("token", ["NaN", "inf", "-Inf"])
def test_nan_and_inf(tmp_path: Path, token: str) -> None:
    lines = [ngsim_line(1, 1), ngsim_line(1, 2, Local_X=token)]
    path = write_ngsim(tmp_path, lines)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 2, "column Local_X", "expected a finite number", repr(token))


def test_non_integer_frame(tmp_path: Path) -> None:
    path = write_ngsim(tmp_path, [ngsim_line(1, 1), ngsim_line(1, 2, Frame_ID="2.5")])
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 2, "column Frame_ID", "expected an integer", "'2.5'")


def test_duplicated_vehicle_frame_with_different_values(tmp_path: Path) -> None:
    lines = [ngsim_line(1, 1), ngsim_line(1, 2), ngsim_line(2, 1), ngsim_line(1, 2, Local_Y="140.5")]
    path = write_ngsim(tmp_path, lines)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 4, "column Local_Y", "exact repeat of line 2", "vehicle 1", "'140.5'")


def test_frames_going_backwards(tmp_path: Path) -> None:
    lines = [ngsim_line(1, 1), ngsim_line(1, 3), ngsim_line(2, 1), ngsim_line(1, 2)]
    path = write_ngsim(tmp_path, lines)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 4, "column Frame_ID", "frames of vehicle 1 increasing", "line 2", "'2'")


@pytest.mark.parametrize("content", [b"", b"\n  \n\r\n"])
def test_empty_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "empty.txt"
    path.write_bytes(content)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 1, "18 whitespace-separated NGSIM columns", "an empty file")


@pytest.mark.parametrize(("column", "value"), [("v_Length", "0.0"), ("v_Width", "-6.0")])
def test_non_positive_ngsim_size(tmp_path: Path, column: str, value: str) -> None:
    path = write_ngsim(tmp_path, [ngsim_line(1, 1), ngsim_line(1, 2, **{column: value})])
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 2, f"column {column}", "expected a positive vehicle")


def test_bad_vehicle_class(tmp_path: Path) -> None:
    path = write_ngsim(tmp_path, [ngsim_line(1, 1, v_Class="4")])
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 1, "column v_Class", "1 (motorcycle), 2 (car) or 3 (truck)", "'4'")


def test_portal_csv_error_counts_the_header_as_line_1(tmp_path: Path) -> None:
    header = (
        "Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,v_length,v_Width,"
        "v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,Time_Headway,Location"
    )
    good = ",".join(ngsim_line(1, 1).split()) + ",us-101"
    bad = ",".join(ngsim_line(1, 2, v_Acc="--").split()) + ",us-101"
    path = tmp_path / "portal.csv"
    path.write_text("\n".join([header, good, bad]) + "\n")
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(path)
    assert_message(err, path, 3, "column v_Acc", "expected a number", "'--'")


# ----------------------------------------------------------------------------------- highD

TRACKS_HEADER = (
    "frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,"
    "backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,"
    "leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId"
)
META = (
    "id,width,height,initialFrame,finalFrame,numFrames,class,drivingDirection\n"
    "1,4,2,1,3,3,Car,2\n2,5,2,1,1,1,Truck,1\n"
)
RECORDING = (
    "id,frameRate,locationId,upperLaneMarkings,lowerLaneMarkings\n1,{rate},2,1.0;5.0;9.0,13.0;17.0;21.0\n"
)


def track(frame: int, vid: int, width: str = "4.0", height: str = "2.0", lane: int = 5) -> str:
    return ",".join(
        [str(frame), str(vid), "10.0", "14.0", width, height, "25.0", "0.0", "0.1", "0.0"]
        + ["0"] * 14
        + [str(lane)]
    )


def write_highd(
    tmp_path: Path, tracks: list[str], header: str = TRACKS_HEADER, meta: str = META, rate: str = "25"
) -> tuple[Path, Path, Path]:
    paths = (tmp_path / "01_tracks.csv", tmp_path / "01_tracksMeta.csv", tmp_path / "01_recordingMeta.csv")
    paths[0].write_text("\n".join([header, *tracks]) + "\n")
    paths[1].write_text(meta)
    paths[2].write_text(RECORDING.format(rate=rate))
    return paths


GOOD_TRACKS = [track(1, 1), track(2, 1), track(3, 1), track(1, 2, lane=3)]


def test_highd_tracks_given_as_ngsim(tmp_path: Path) -> None:
    tracks, _, _ = write_highd(tmp_path, GOOD_TRACKS)
    with pytest.raises(DataFormatError) as err:
        read_ngsim_file(tracks)
    assert_message(err, tracks, 1, "this looks like a highD tracks file; use data=highd")


def test_highd_missing_column(tmp_path: Path) -> None:
    header = TRACKS_HEADER.replace("yVelocity", "yVel")
    paths = write_highd(tmp_path, GOOD_TRACKS, header=header)
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 1, "column yVelocity", "a column named 'yVelocity'")


def test_highd_vehicle_missing_from_tracks_meta(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, [*GOOD_TRACKS, track(1, 7), track(2, 7)])
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 6, "column id", "a vehicle id listed in 01_tracksMeta.csv", "'7'")


@pytest.mark.parametrize("rate", ["0", "-25"])
def test_highd_frame_rate_not_positive(tmp_path: Path, rate: str) -> None:
    paths = write_highd(tmp_path, GOOD_TRACKS, rate=rate)
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[2], 2, "column frameRate", "a positive frame rate")


@pytest.mark.parametrize(
    ("column", "row"), [("width", track(2, 1, width="-4.0")), ("height", track(2, 1, height="0"))]
)
def test_highd_non_positive_size(tmp_path: Path, column: str, row: str) -> None:
    paths = write_highd(tmp_path, [track(1, 1), row, track(3, 1)])
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 3, f"column {column}", "expected a positive vehicle")


def test_highd_duplicate_and_backwards_frames(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, [track(1, 1), track(2, 1), track(2, 1, width="4.5")])
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 4, "column width", "exact repeat of line 3")
    paths = write_highd(tmp_path, [track(1, 1), track(3, 1), track(2, 1)])
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 4, "column frame", "frames of vehicle 1 increasing")


def test_highd_truncated_last_line(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, [track(1, 1), track(2, 1), track(3, 1)[:25]])
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 4, "truncated", "expected 25 fields")


def test_highd_lane_outside_the_markings(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, [track(1, 1), track(2, 1, lane=3)])
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[0], 3, "column laneId", "a laneId in 5..6 for drivingDirection 2", "'3'")


def test_highd_unknown_class(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, GOOD_TRACKS, meta=META.replace("Truck", "Tractor"))
    with pytest.raises(DataFormatError) as err:
        read_highd_recording(*paths)
    assert_message(err, paths[1], 3, "column class", "Car, Truck, Bus or Motorcycle", "'Tractor'")


def test_highd_missing_companion_file(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, GOOD_TRACKS)
    paths[1].unlink()
    with pytest.raises(DataFormatError) as err:
        read_highd(tmp_path)
    assert_message(err, paths[2], None, "01_tracksMeta.csv")
