"""Atomic file writes: the content goes to a temporary file beside the target, which is then
renamed over it (`os.replace`), so a reader sees the old file or the new one, never half of one.
On any error the temporary file is removed and the target is left as it was; an OSError of the
write itself (an unwritable or read-only directory, a full disk) is a WriteError naming the
target, never the temporary file."""

import os
import re
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

BinaryWriter = Callable[[BinaryIO], object]
"""A function that writes the content to an open binary file (e.g. `lambda f: np.savez(f, ...)`)."""

TEMPORARY_NAME = re.compile(r"^\..+\.\d+\.[0-9a-f]{8}\.tmp$")
"""The name of a temporary file `_temporary_sibling` makes (`.<name>.<pid>.<random>.tmp`)."""


class WriteError(OSError):
    """A target that could not be written (`filename`: the target; `errno` / `strerror`: why)."""


def _write_error(target: Path, error: OSError) -> WriteError:
    return WriteError(error.errno, error.strerror or str(error) or type(error).__name__, str(target))


def temporary_files(directory: Path) -> list[Path]:
    """The temporary files of atomic writes in `directory` (a crashed writer's, or in progress)."""
    try:
        return sorted(p for p in directory.iterdir() if TEMPORARY_NAME.match(p.name) and p.is_file())
    except OSError:
        return []


def _temporary_sibling(target: Path) -> Path:
    """A new, empty file `.<name>.<pid>.<random>.tmp` beside `target` (created exclusively,
    with the permissions of an ordinary new file)."""
    while True:
        tmp = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return tmp


def atomic_write(path: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """Call `write(tmp)` on a temporary file beside `path`, then rename it over `path`; returns
    `path`. Creates the parent directories. On error the temporary file is removed; an OSError
    of creating, writing (naming the temporary file or no file) or renaming it is a WriteError."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = _temporary_sibling(target)
    except OSError as error:
        raise _write_error(target, error) from error
    try:
        write(tmp)
        os.replace(tmp, target)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        if error.filename in (None, str(tmp), tmp) and not isinstance(error, WriteError):
            raise _write_error(target, error) from error
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def atomic_write_bytes(path: str | os.PathLike, data: bytes | BinaryWriter) -> Path:
    """Write `data` atomically: the bytes themselves, or a function writing them to an open file."""

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            if isinstance(data, bytes | bytearray | memoryview):
                handle.write(data)
            else:
                data(handle)

    return atomic_write(path, write)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 text atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
