"""Nothing under data.root is left out silently: an unreadable directory or a symbolic-link loop
is refused naming the path; a dangling link is skipped with a warning."""

import os
from pathlib import Path

import pytest

from epn_lightning.data.errors import SkippedFileWarning
from epn_lightning.data.highd import highd_raw_files
from epn_lightning.data.ngsim import ngsim_raw_files
from epn_lightning.data.rawio import files_under
from epn_lightning.errors import InputFileError, format_error
from tests.test_bad_input import GOOD_TRACKS, ngsim_line, write_highd, write_ngsim
from tests.test_cli_errors import assert_refused, prepare


def highd_root(tmp_path: Path) -> Path:
    """root/a/01_* and root/b/02_*: two complete highD recordings in two subdirectories."""
    for folder, prefix in (("a", "01"), ("b", "02")):
        (tmp_path / "root" / folder).mkdir(parents=True)
        for path in write_highd(tmp_path / "root" / folder, GOOD_TRACKS):
            path.rename(path.with_name(path.name.replace("01_", f"{prefix}_")))
    return tmp_path / "root"


def test_an_unreadable_subdirectory_is_refused_naming_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The issue's reproduction: rglob skipped a chmod-000 subdirectory without a word (run as
    any user: os.scandir is made to refuse it, as the kernel would)."""
    root = highd_root(tmp_path)
    scandir = os.scandir

    def refusing(path: os.PathLike[str] | str) -> object:
        if Path(path) == root / "b":
            raise PermissionError(13, "Permission denied", str(path))
        return scandir(path)

    monkeypatch.setattr(os, "scandir", refusing)
    with pytest.raises(InputFileError) as info:
        highd_raw_files(root)
    assert format_error("epn-prepare", info.value) == (
        f"epn-prepare: error: {root / 'b'}: expected a readable directory under data.root, "
        "found permission denied"
    )


def test_an_unreadable_root_is_not_an_empty_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tmp_path / "ngsim"
    root.mkdir()
    write_ngsim(root, [ngsim_line(1, f) for f in (1, 2, 3)])
    monkeypatch.setattr(
        os, "scandir", lambda path: (_ for _ in ()).throw(PermissionError(13, "Permission denied"))
    )
    with pytest.raises(
        InputFileError,
        match=f"{root}: expected a readable directory under data.root, found permission denied",
    ):
        ngsim_raw_files(root)


def test_links_are_followed_once_and_dangling_ones_warned(tmp_path: Path) -> None:
    root = highd_root(tmp_path)
    (tmp_path / "elsewhere").mkdir()
    write_ngsim(tmp_path / "elsewhere", [ngsim_line(1, 1)], name="c.txt")
    (root / "linked").symlink_to(tmp_path / "elsewhere")
    (root / "gone").symlink_to(tmp_path / "nothing")
    with pytest.warns(SkippedFileWarning, match=f"{root / 'gone'}: skipped, a symbolic link to nothing"):
        files = files_under(root)
    assert [p.relative_to(root).as_posix() for p in files] == [
        "a/01_recordingMeta.csv",
        "a/01_tracks.csv",
        "a/01_tracksMeta.csv",
        "b/02_recordingMeta.csv",
        "b/02_tracks.csv",
        "b/02_tracksMeta.csv",
        "linked/c.txt",
    ]


def test_a_link_to_itself_is_refused(tmp_path: Path) -> None:
    root = highd_root(tmp_path)
    (root / "a" / "self").symlink_to(root / "a" / "self")
    with pytest.raises(InputFileError) as info:
        highd_raw_files(root)
    assert str(info.value) == (
        f"{root / 'a' / 'self'}: expected a readable file or directory under data.root, "
        "found too many levels of symbolic links"
    )


def test_prepare_refuses_a_symlink_loop_in_one_line(tmp_path: Path) -> None:
    """The issue's reproduction: a link back to data.root was skipped without a word."""
    root = highd_root(tmp_path)
    (root / "b" / "up").symlink_to(root)
    result = prepare(tmp_path, "data=highd", f"data.root={root}")
    line = assert_refused(result, "epn-prepare", str(root / "b" / "up"))
    assert line == (
        f"epn-prepare: error: {root / 'b' / 'up'}: expected each directory under data.root once "
        f"(no symbolic-link loops), found the directory {root} again"
    )
