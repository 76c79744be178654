"""The samples behind a datamodule: the raw files under its root, read into recordings and turned
into sample arrays, kept as one verified cache entry (data/cache.py), and the samples per split
that entry holds. TrajectoryDataModule (data/datamodule.py) serves them to Lightning."""

import contextlib
import importlib.resources
import json
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from epn_lightning.data.cache import (
    CacheWarning,
    CorruptCacheError,
    cache_key,
    cache_lock,
    cache_path,
    entry_identity,
    load_arrays,
    save_entry,
    save_summary,
    summary_path,
)
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.counterfactual import factual_root
from epn_lightning.data.plausibility import total_checks
from epn_lightning.data.samples import SAMPLE_FORMAT, build_arrays, summarize, verify_arrays
from epn_lightning.data.schema import Recording
from epn_lightning.data.split import SPLIT_NAMES
from epn_lightning.errors import EmptySplitError

Progress = Callable[[Iterable[Recording]], Iterable[Recording]]

SMALL_SPLIT_SAMPLES = 100
"""A split with fewer samples than this gets a SmallSplitWarning: its metrics are noise."""


class SmallSplitWarning(UserWarning):
    """A split so small that its metrics say little."""


def bundled_root(dataset: str) -> Path:
    """The package's bundled SIMULATED sample recordings of `dataset`."""
    return Path(str(importlib.resources.files("epn_lightning") / "sample_data" / dataset))


class CachedSamples:
    """The raw files of `data_root` and the cache entry of their samples under `cache_dir`.

    A base of TrajectoryDataModule, whose `__init__` sets the state below; its subclasses name the
    dataset's files and reader (`raw_files`, `read_recordings`).
    """

    dataset_name: ClassVar[str]
    root: Path | None
    cache_dir: Path
    preprocess: PreprocessConfig
    _cache_file: Path | None
    _cache_key: str | None
    _input_files: list[Path] | None
    _loaded: dict[str, np.ndarray] | None
    _summary: dict[str, Any] | None

    def raw_files(self, root: Path) -> list[Path]:
        """The raw files under `root` that go into the cache key (listed once, see `input_files`)."""
        raise NotImplementedError

    def read_recordings(self, files: list[Path]) -> list[Recording]:
        """Read and validate every recording of `files` (raises DataFormatError)."""
        raise NotImplementedError

    def input_files(self) -> list[Path]:
        """`raw_files` of data_root (of its factual world F/ for a counterfactual root), listed
        (and unusable files warned about) once."""
        if self._input_files is None:
            self._input_files = self.raw_files(factual_root(self.data_root))
        return self._input_files

    def default_root(self) -> Path:
        return bundled_root(self.dataset_name)

    def input_fingerprint(self) -> str:
        """Extra cache-key text identifying input that is not in raw files (default: none)."""
        return ""

    @property
    def data_root(self) -> Path:
        return self.root if self.root is not None else self.default_root()

    def cache_file(self) -> Path:
        """The cache entry of this data and these settings (the key is computed once)."""
        if self._cache_file is None:
            extra = f"{SAMPLE_FORMAT};{self.input_fingerprint()}"
            self._cache_key = cache_key(self.input_files(), self.preprocess, self.dataset_name, extra)
            self._cache_file = cache_path(self.cache_dir, self.dataset_name, self._cache_key)
        return self._cache_file

    def cache_entry_key(self) -> str:
        """The full cache key of `cache_file` (stored inside the entry and its summary)."""
        self.cache_file()
        assert self._cache_key is not None
        return self._cache_key

    def build_cache(self, progress: Progress | None = None, keep: bool = False) -> dict[str, Any]:
        """Build the cache unless a verified entry is there; return the summary (with
        `cache_hit`, `seconds`). Holds the cache directory's lock throughout, so a concurrent
        prepare waits and then hits. A corrupt entry, or one that holds another key or dataset
        than its name stands for, is rebuilt with a CacheWarning. `keep`
        holds the arrays for `setup` (otherwise they are dropped: a datamodule that ddp_spawn
        pickles into its workers must not carry them)."""
        started = time.perf_counter()
        path = self.cache_file()
        with cache_lock(self.cache_dir):
            if path.exists():
                arrays = self._verified_entry(path)
                if arrays is not None:
                    self._loaded = arrays if keep else None
                    summary = self._entry_summary(path, arrays, self.cache_entry_key())
                    summary.update(
                        cache_hit=True, seconds=time.perf_counter() - started, cache_file=str(path)
                    )
                    self._summary = summary
                    return summary
            self._summary = self._build_entry(path, started, progress, keep)
            return self._summary

    def _verified_entry(self, path: Path) -> dict[str, np.ndarray] | None:
        """The entry's arrays, verified (its key and dataset too); None (entry removed, warned)
        when it is corrupt or another entry's."""
        try:
            arrays = load_arrays(path)
            entry_identity(path, arrays, self.cache_entry_key(), self.dataset_name)
            verify_arrays(arrays)
        except CorruptCacheError as error:
            warnings.warn(f"{path}: corrupt cache entry ({error}); rebuilding it", CacheWarning, stacklevel=3)
            with contextlib.suppress(OSError):  # a read-only cache: the rebuild's write names it
                path.unlink(missing_ok=True)
                summary_path(path).unlink(missing_ok=True)
            return None
        return arrays

    @staticmethod
    def _entry_summary(path: Path, arrays: dict[str, np.ndarray], key: str) -> dict[str, Any]:
        """The summary written beside the entry, if it is this entry's; else one from the arrays."""
        try:
            summary = json.loads(summary_path(path).read_text())
        except (OSError, ValueError):
            return summarize(arrays)
        return summary if isinstance(summary, dict) and summary.get("cache_key") == key else summarize(arrays)

    def _build_entry(
        self, path: Path, started: float, progress: Progress | None, keep: bool
    ) -> dict[str, Any]:
        entry_summary = summary_path(path)
        recordings = self.read_recordings(self.input_files())
        arrays = build_arrays(recordings, self.preprocess, progress)
        save_entry(path, arrays, self.cache_entry_key(), self.dataset_name)
        self._loaded = arrays if keep else None
        summary = {"dataset": self.dataset_name, "root": str(self.data_root), **summarize(arrays)}
        summary["raw_rows"] = int(sum(len(r.tracks) for r in recordings))
        summary["plausibility"] = total_checks(r.checks for r in recordings)
        summary.update(
            cache_file=str(path), cache_key=self.cache_entry_key(), seconds=time.perf_counter() - started
        )
        save_summary(entry_summary, summary)
        summary["cache_hit"] = False
        return summary

    def check_splits(self, needed: Iterable[str] | None = None) -> dict[str, int]:
        """Build (or find) the cache and return its samples per split. EmptySplitError when one
        of `needed` (default: every split with a non-zero fraction) has no sample; a
        SmallSplitWarning for each with fewer than SMALL_SPLIT_SAMPLES."""
        summary = self._summary if self._summary is not None else self.build_cache()
        counts = dict(summary["samples_per_split"])
        if needed is None:
            needed = [s for s, f in zip(SPLIT_NAMES, self.preprocess.split, strict=True) if f > 0]
        needed = list(needed)
        found = ", ".join(f"{split} {counts[split]}" for split in SPLIT_NAMES)
        empty = [split for split in needed if counts[split] == 0]
        if empty:
            raise EmptySplitError(
                self.data_root,
                f"samples in the {', '.join(needed)} split{'s' if len(needed) > 1 else ''}",
                found=f"none in {', '.join(empty)} (samples per split: {found})",
                hint=f"more recordings or vehicles are needed: data.preprocess.split = "
                f"{list(self.preprocess.split)} (train : val : test, by target vehicle) leaves "
                f"{' and '.join(empty)} without a target",
            )
        for split in needed:
            if counts[split] < SMALL_SPLIT_SAMPLES:
                warnings.warn(
                    f"{self.data_root}: the {split} split has only {counts[split]} samples "
                    f"(samples per split: {found}); its metrics will be noise",
                    SmallSplitWarning,
                    stacklevel=2,
                )
        return counts
