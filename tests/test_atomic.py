"""The one atomic writer (epn_lightning.atomic) that every file of the project goes through."""

import os
from pathlib import Path

import pytest

from epn_lightning.atomic import atomic_write, atomic_write_bytes, atomic_write_text


def test_writes_create_parents_and_leave_only_the_target(tmp_path: Path) -> None:
    text = atomic_write_text(tmp_path / "a" / "b.json", "{}\n")
    data = atomic_write_bytes(tmp_path / "a" / "c.bin", b"\x00\x01")
    streamed = atomic_write_bytes(tmp_path / "a" / "d.bin", lambda handle: handle.write(b"xyz"))
    drawn = atomic_write(tmp_path / "a" / "e.txt", lambda tmp: tmp.write_text("e"))
    assert (text.read_text(), data.read_bytes(), streamed.read_bytes(), drawn.read_text()) == (
        "{}\n",
        b"\x00\x01",
        b"xyz",
        "e",
    )
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["b.json", "c.bin", "d.bin", "e.txt"]


@pytest.mark.parametrize("kind", ["path", "handle"])
def test_a_failing_writer_leaves_neither_the_target_nor_a_temporary_file(tmp_path: Path, kind: str) -> None:
    def fail_path(tmp: Path) -> None:
        tmp.write_text("partial")
        raise RuntimeError("disk full")

    def fail_handle(handle) -> None:
        handle.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        if kind == "path":
            atomic_write(tmp_path / "out.json", fail_path)
        else:
            atomic_write_bytes(tmp_path / "out.json", fail_handle)
    assert list(tmp_path.iterdir()) == []


def test_a_failing_rewrite_keeps_the_old_file(tmp_path: Path) -> None:
    target = atomic_write_text(tmp_path / "metrics.json", "old")

    def fail(tmp: Path) -> None:
        tmp.write_text("new, half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, fail)
    assert target.read_text() == "old" and list(tmp_path.iterdir()) == [target]
    atomic_write_text(target, "new")
    assert target.read_text() == "new" and list(tmp_path.iterdir()) == [target]


def test_files_get_the_permissions_of_an_ordinary_new_file(tmp_path: Path) -> None:
    umask = os.umask(0o022)
    os.umask(umask)
    plain = tmp_path / "plain"
    plain.write_text("x")
    written = atomic_write_text(tmp_path / "atomic", "x")
    assert written.stat().st_mode & 0o777 == plain.stat().st_mode & 0o777 == 0o666 & ~umask
