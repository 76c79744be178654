"""Preprocessed-array cache: a key over the raw files' content and every setting, atomic npz
write, verified read, and a lock so that concurrent prepares build once."""

import fcntl
import hashlib
import json
import os
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from epn_lightning.atomic import atomic_write_bytes
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.errors import DataFormatError

CACHE_VERSION = 3
"""Bump whenever the sample construction changes, so older caches are never reused."""
DIGEST = "sha256"
"""Hash of the raw files' content (streamed; see README for its cost next to parsing)."""


class CorruptCacheError(ValueError):
    """A cache entry that cannot be read back or whose arrays are inconsistent."""


class CacheWarning(UserWarning):
    """A corrupt cache entry, removed and rebuilt."""


def file_digest(path: Path) -> str:
    """Hex digest of the file's bytes, streamed in blocks (constant memory)."""
    with open(path, "rb") as handle:
        return hashlib.file_digest(handle, DIGEST).hexdigest()


def raw_file_digests(raw_files: Iterable[Path]) -> list[tuple[str, str]]:
    """(name, content digest) of each file, sorted by path; two files with the same content
    under different names raise DataFormatError (one recording would count twice)."""
    out: list[tuple[str, str]] = []
    seen: dict[str, Path] = {}
    for path in sorted(Path(p) for p in raw_files):
        digest = file_digest(path)
        if digest in seen:
            raise DataFormatError(
                path,
                "raw files with distinct content",
                found=f"the same content as {seen[digest]}",
                hint="remove the copy: its vehicles would be split independently and leak between splits",
            )
        seen[digest] = path
        out.append((path.name, digest))
    return out


def cache_key(raw_files: Iterable[Path], cfg: PreprocessConfig, dataset: str, extra: str = "") -> str:
    """sha256 hex digest of the raw files (name, content digest), every setting, version, dataset.

    `extra` adds anything else that identifies the input (e.g. a content hash of in-memory data).
    """
    files = [list(entry) for entry in raw_file_digests(raw_files)]
    payload = {
        "files": files,
        "preprocess": cfg.to_dict(),
        "version": CACHE_VERSION,
        "dataset": dataset,
        "extra": extra,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=list).encode()).hexdigest()


def cache_path(cache_dir: str | Path, dataset: str, key: str) -> Path:
    """`<cache_dir>/<dataset>-<key[:16]>.npz`."""
    return Path(cache_dir) / f"{dataset}-{key[:16]}.npz"


def save_arrays(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write `arrays` as an uncompressed npz, atomically."""
    atomic_write_bytes(path, lambda handle: np.savez(handle, **arrays))


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of an npz written by `save_arrays` (no pickles allowed); CorruptCacheError
    when the file cannot be read back (truncated, overwritten, not an npz)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as error:
        raise CorruptCacheError(
            f"{path}: unreadable cache entry ({type(error).__name__}: {error})"
        ) from error


@contextmanager
def cache_lock(cache_dir: Path) -> Iterator[None]:
    """An exclusive lock (fcntl.flock) on the cache directory: a second prepare of the same
    cache waits here until the first has written its entry, then finds it."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(cache_dir, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def save_summary(path: Path, summary: Mapping[str, Any]) -> None:
    """Write a JSON summary atomically."""
    text = json.dumps(summary, indent=2, sort_keys=False).encode()
    atomic_write_bytes(path, text)
