"""Preprocessed-array cache: a key over the raw files' content and every setting, atomic npz
write, verified read, and a lock so that concurrent prepares build once (`filelock` on
`.cache.lock` inside the cache directory: a file opened for writing, so it locks on NFS too).

An entry carries its key and dataset inside the file (`ENTRY_KEY`, `ENTRY_DATASET`); a file whose
identity is not the one its name stands for is rebuilt. Every write into the cache directory
happens under its lock, so the temporary files found there while holding it are a crashed
writer's, and are removed. A populated cache directory that cannot be written is read."""

import errno
import hashlib
import json
import zipfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from filelock import FileLock

from epn_lightning.atomic import atomic_write_bytes, temporary_files
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.errors import DataFormatError

CACHE_VERSION = 4
"""Bump whenever the sample construction changes, so older caches are never reused (4: an entry
carries its key and dataset)."""
DIGEST = "sha256"
"""Hash of the raw files' content (streamed; see README for its cost next to parsing)."""


class CorruptCacheError(ValueError):
    """A cache entry that cannot be read back or whose arrays are inconsistent."""


class CacheWarning(UserWarning):
    """A corrupt cache entry or one of another key, removed and rebuilt; a summary not written."""


LOCK_FILE = ".cache.lock"
"""The lock file of a cache directory (`cache_lock`); it stays between locks."""
UNWRITABLE = frozenset({errno.EACCES, errno.EPERM, errno.EROFS})
"""Why a lock file cannot be made: a cache directory this process cannot write."""

ENTRY_KEY = "cache_key"
ENTRY_DATASET = "cache_dataset"
"""The arrays of an entry holding its cache key and dataset name (0-d strings)."""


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


def save_entry(path: Path, arrays: Mapping[str, np.ndarray], key: str, dataset: str) -> None:
    """Write a cache entry: `arrays` and the key and dataset it was built for."""
    save_arrays(path, {**arrays, ENTRY_KEY: np.array(key), ENTRY_DATASET: np.array(dataset)})


def entry_identity(path: Path, arrays: dict[str, np.ndarray], key: str, dataset: str) -> None:
    """Remove the identity arrays from an entry's `arrays`; CorruptCacheError when they are
    missing or name another key or dataset (e.g. a file copied over another entry's name)."""
    stored = {name: arrays.pop(name, None) for name in (ENTRY_KEY, ENTRY_DATASET)}
    if any(value is None or value.shape != () for value in stored.values()):
        raise CorruptCacheError(f"{path}: no cache key and dataset inside the entry")
    found_key, found_dataset = str(stored[ENTRY_KEY]), str(stored[ENTRY_DATASET])
    if (found_key, found_dataset) != (key, dataset):
        raise CorruptCacheError(
            f"{path}: holds the entry of {found_dataset}-{found_key[:16]}, not of {dataset}-{key[:16]}"
        )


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
    """An exclusive lock on the cache directory (a `filelock.FileLock` on its LOCK_FILE): a
    second prepare of the same cache, on this host or another sharing the file system, waits here
    until the first has written its entry, then finds it. Every cache write happens under it, so
    the temporary files there are a crashed writer's: they are removed. A directory where the
    lock file cannot be made is one nothing can be written to: it is read without a lock."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    lock: FileLock | None = FileLock(cache_dir / LOCK_FILE)
    try:
        lock.acquire()
    except OSError as error:
        if error.errno not in UNWRITABLE:
            raise
        lock = None
    if lock is None:
        yield  # a read-only cache: no writer can change it
        return
    try:
        remove_stale_temporaries(cache_dir)
        yield
    finally:
        lock.release()


def remove_stale_temporaries(cache_dir: Path) -> list[Path]:
    """Remove the atomic writes' temporary files of `cache_dir` (call with its lock held);
    returns those removed (none in a directory that cannot be written)."""
    removed = []
    for tmp in temporary_files(cache_dir):
        try:
            tmp.unlink()
        except FileNotFoundError:
            continue
        except OSError:
            break  # a read-only directory: nothing can be removed, nor written
        removed.append(tmp)
    return removed


LATEST_SUMMARY = "prepare_summary.json"
"""The cache directory's pointer to its latest prepare: a copy of that prepare's summary, with
`summary_file` naming the entry's own summary (`summary_path`)."""


def summary_path(entry: Path) -> Path:
    """The summary of a cache entry, beside it: `<dataset>-<key[:16]>.json`."""
    return entry.with_suffix(".json")


def save_summary(path: Path, summary: Mapping[str, Any]) -> None:
    """Write a JSON summary atomically."""
    text = json.dumps(summary, indent=2, sort_keys=False).encode()
    atomic_write_bytes(path, text)


def save_latest_summary(cache_dir: Path, summary: Mapping[str, Any]) -> Path:
    """Point the cache directory's LATEST_SUMMARY at the entry `summary` describes (`cache_file`)
    and return that entry's own summary file, named in the pointer as `summary_file`. Call with
    the cache lock held; WriteError where the directory cannot be written."""
    own = summary_path(Path(summary["cache_file"]))
    save_summary(cache_dir / LATEST_SUMMARY, {**summary, "summary_file": str(own)})
    return own
