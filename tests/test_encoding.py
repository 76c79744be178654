"""Raw files that are not UTF-8 text (UTF-16, random bytes spliced in) are refused naming the
file, the line and the column, never a UnicodeDecodeError traceback."""

import random
import re
from pathlib import Path

import pytest

from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.highd import read_highd_recording
from epn_lightning.data.ngsim import read_ngsim_file
from epn_lightning.errors import format_error
from tests.test_bad_input import GOOD_TRACKS, ngsim_line, write_highd, write_ngsim
from tests.test_cli_errors import assert_refused, prepare

HINT = "save the file as UTF-8 (or ASCII) text; bytes that are not text mean a damaged copy"


def test_a_latin1_byte_in_an_ngsim_field_names_line_and_column(tmp_path: Path) -> None:
    path = write_ngsim(tmp_path, [ngsim_line(1, f) for f in (1, 2, 3)])
    lines = path.read_bytes().split(b"\n")
    fields = lines[1].split(b" ")
    fields[5] = b"1\xe92.0"  # Local_Y, the 6th field, as Latin-1 would write 'é'
    lines[1] = b" ".join(fields)
    path.write_bytes(b"\n".join(lines))
    offset = len(lines[0]) + 1 + len(b" ".join(fields[:5])) + 2
    with pytest.raises(DataFormatError) as info:
        read_ngsim_file(path)
    assert format_error("epn-prepare", info.value) == (
        f"epn-prepare: error: {path}, line 2, column Local_Y: expected UTF-8 text, "
        f"found 'byte 0xE9 at byte offset {offset}, not UTF-8 text'\nepn-prepare: hint: {HINT}"
    )


def test_random_bytes_spliced_into_highd_tracks_name_line_and_column(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, GOOD_TRACKS)
    raw = paths[0].read_bytes()
    start = raw.index(b"\n") + 1 + 12  # inside line 2 "1,1,10.0,14.0,...": y, the 4th field
    assert raw[:start].split(b"\n")[1].count(b",") == 3
    noise = random.Random(0).randbytes(4096)
    paths[0].write_bytes(raw[:start] + b"\xff" + noise + raw[start:])
    with pytest.raises(DataFormatError) as info:
        read_highd_recording(*paths)
    assert (info.value.line, info.value.column) == (2, "y")
    assert str(info.value) == (
        f"{paths[0]}, line 2, column y: expected UTF-8 text, "
        f"found 'byte 0xFF at byte offset {start}, not UTF-8 text'"
    )


def test_utf16_without_a_byte_order_mark_is_named(tmp_path: Path) -> None:
    paths = write_highd(tmp_path, GOOD_TRACKS)
    paths[0].write_bytes(paths[0].read_text().encode("utf-16-le"))
    with pytest.raises(DataFormatError) as info:
        read_highd_recording(*paths)
    assert str(info.value) == (
        f"{paths[0]}, line 1, column 1: expected UTF-8 text, found 'byte 0x00 at byte offset 1, "
        "not UTF-8 text (NUL bytes throughout: UTF-16 text?)'"
    )


def test_prepare_refuses_a_utf16_tracks_file_in_one_line(tmp_path: Path) -> None:
    """The issue's reproduction: a UTF-16 01_tracks.csv gave a UnicodeDecodeError traceback."""
    raw = tmp_path / "raw"
    raw.mkdir()
    paths = write_highd(raw, GOOD_TRACKS)
    paths[0].write_bytes(paths[0].read_text().encode("utf-16"))  # with a byte-order mark
    result = prepare(tmp_path, "data=highd", f"data.root={raw}")
    line = assert_refused(result, "epn-prepare", str(paths[0]))
    expected = "expected UTF-8 text, found 'UTF-16 text (byte-order mark FF FE)'"
    assert line == f"epn-prepare: error: {paths[0]}, line 1: {expected}"
    assert f"epn-prepare: hint: {HINT}" in result.stderr
    assert not re.search("UnicodeDecodeError", result.stderr)
