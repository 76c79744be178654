"""Preprocessed-array cache: a key over raw files and settings, atomic npz write, fast read."""

import hashlib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from epn_lightning.data.config import PreprocessConfig

CACHE_VERSION = 1
"""Bump whenever the sample construction changes, so older caches are never reused."""


def cache_key(raw_files: Iterable[Path], cfg: PreprocessConfig, dataset: str, extra: str = "") -> str:
    """sha256 hex digest of the raw files (name, size, mtime_ns), every setting, version, dataset.

    `extra` adds anything else that identifies the input (e.g. a content hash of in-memory data).
    """
    files = []
    for path in sorted(Path(p) for p in raw_files):
        stat = path.stat()
        files.append([path.name, stat.st_size, stat.st_mtime_ns])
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


def atomic_write_bytes(path: Path, write: Any) -> None:
    """Call `write(file)` on `<path>.tmp-<pid>`, then rename onto `path`; no temp file survives."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def save_arrays(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write `arrays` as an uncompressed npz, atomically."""
    atomic_write_bytes(path, lambda handle: np.savez(handle, **arrays))


def load_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of an npz written by `save_arrays` (no pickles allowed)."""
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


def save_summary(path: Path, summary: Mapping[str, Any]) -> None:
    """Write a JSON summary atomically."""
    text = json.dumps(summary, indent=2, sort_keys=False).encode()
    atomic_write_bytes(path, lambda handle: handle.write(text))
