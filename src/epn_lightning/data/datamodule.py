"""Lightning DataModules: raw recordings -> cached sample arrays -> TrajectoryBatch loaders."""

import contextlib
import importlib.resources
import json
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, ClassVar

import lightning.pytorch as pl
import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf
from torch.utils.data import DataLoader, Sampler

from epn_lightning.conf_path import yaml_defaults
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
from epn_lightning.data.dataset import TrajectoryDataset, collate_batch
from epn_lightning.data.plausibility import total_checks
from epn_lightning.data.resume import ResumeSampler, consumed_batches
from epn_lightning.data.sampler import EpochShuffleSampler, GroupedShuffleSampler, ShardSampler
from epn_lightning.data.samples import SAMPLE_FORMAT, build_arrays, summarize, verify_arrays
from epn_lightning.data.schema import Recording
from epn_lightning.data.split import SPLIT_NAMES
from epn_lightning.errors import ConfigValueError, EmptySplitError

TRAIN_SAMPLERS: tuple[str, ...] = ("shuffle", "group_target")
"""Training orders: a plain shuffle, or a shuffle that keeps the samples of one target row together."""

Progress = Callable[[Iterable[Recording]], Iterable[Recording]]

DATA_IDENTITY_KEY = "epn_data_identity"
"""Key of `TrajectoryDataModule.data_identity()` in the datamodule's checkpoint state."""
SMALL_SPLIT_SAMPLES = 100
"""A split with fewer samples than this gets a SmallSplitWarning: its metrics are noise."""
SPLIT_SETTINGS: tuple[str, ...] = ("split", "split_seed", "split_by")
"""Preprocessing settings that choose the split, not the samples' content."""


class SmallSplitWarning(UserWarning):
    """A split so small that its metrics say little."""


_DATA = yaml_defaults("data/_base.yaml")
"""The datamodule settings' defaults: conf/data/_base.yaml (the one place they are written)."""


def as_preprocess_config(value: dict[str, Any] | DictConfig | PreprocessConfig | None) -> PreprocessConfig:
    """A PreprocessConfig from a config object, a mapping (unknown keys raise) or None (defaults)."""
    if value is None:
        return PreprocessConfig()
    if isinstance(value, PreprocessConfig):
        return value
    if isinstance(value, DictConfig):
        value = OmegaConf.to_container(value, resolve=True)  # type: ignore[assignment]
    return PreprocessConfig.from_dict(dict(value))  # type: ignore[arg-type]


def validate_preprocess(cfg: PreprocessConfig) -> PreprocessConfig:
    """Reject settings that cannot produce samples, before any work starts (ConfigValueError
    naming the first bad key; the others, if any, in its hint)."""
    problems: list[tuple[str, str, object]] = []  # (key under data.preprocess, expected, found)
    if cfg.kinematics not in ("raw", "smoothed"):
        problems.append(("kinematics", "'raw' or 'smoothed'", cfg.kinematics))
    if cfg.grid.kind not in ("metric", "lane"):
        problems.append(("grid.kind", "'metric' or 'lane'", cfg.grid.kind))
    if cfg.savgol_window % 2 == 0 or cfg.savgol_window <= cfg.savgol_order:
        problems.append(
            ("savgol_window", f"an odd number > savgol_order ({cfg.savgol_order})", cfg.savgol_window)
        )
    for key in ("history_steps", "future_steps"):
        if getattr(cfg, key) < 1:
            problems.append((key, "an integer >= 1", getattr(cfg, key)))
    for key in ("rows", "cols"):
        if getattr(cfg.grid, key) < 1:
            problems.append((f"grid.{key}", "an integer >= 1", getattr(cfg.grid, key)))
    if cfg.sample_rate_hz <= 0:
        problems.append(("sample_rate_hz", "a positive rate (Hz)", cfg.sample_rate_hz))
    if cfg.split_by not in ("vehicle", "time"):
        problems.append(("split_by", "'vehicle' or 'time'", cfg.split_by))
    if len(cfg.split) != 3 or min(cfg.split) < 0 or sum(cfg.split) <= 0:
        problems.append(("split", "three non-negative fractions (train, val, test)", list(cfg.split)))
    if problems:
        key, expected, found = problems[0]
        others = [f"data.preprocess.{k} (expected {e}, found {f!r})" for k, e, f in problems[1:]]
        hint = "also wrong: " + "; ".join(others) if others else None
        raise ConfigValueError(f"data.preprocess.{key}", expected, found, hint=hint)
    return cfg


def bundled_root(dataset: str) -> Path:
    """The package's bundled SIMULATED sample recordings of `dataset`."""
    return Path(str(importlib.resources.files("epn_lightning") / "sample_data" / dataset))


class TrajectoryDataModule(pl.LightningDataModule):
    """Base datamodule; subclasses name the dataset and its reader.

    `prepare_data` builds the cache if it is missing (once per node), `setup` loads it.
    `limit_samples` caps every split at that many samples (a fixed, deterministic subset).
    """

    dataset_name: ClassVar[str] = "trajectory"

    def __init__(
        self,
        root: str | None = None,
        cache_dir: str = ".cache/epn",
        batch_size: int = _DATA["batch_size"],
        num_workers: int = 0,
        preprocess: dict[str, Any] | DictConfig | PreprocessConfig | None = None,
        pin_memory: bool = False,
        limit_samples: int | None = None,
        name: str | None = None,
        shuffle_seed: int = 0,
        sampler: str = _DATA["sampler"],
    ) -> None:
        super().__init__()
        if name is not None and name != self.dataset_name:
            raise ConfigValueError(
                "data.name", f"{self.dataset_name!r} (the dataset {type(self).__name__} reads)", name
            )
        self.root = Path(root) if root is not None else None
        self.cache_dir = Path(cache_dir)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.preprocess = validate_preprocess(as_preprocess_config(preprocess))
        self.pin_memory = bool(pin_memory)
        self.limit_samples = None if limit_samples is None else int(limit_samples)
        self.shuffle_seed = int(shuffle_seed)
        if sampler not in TRAIN_SAMPLERS:
            raise ValueError(f"data.sampler must be one of {TRAIN_SAMPLERS}, got {sampler!r}")
        self.sampler = sampler
        self.arrays: dict[str, np.ndarray] | None = None
        self.datasets: dict[str, TrajectoryDataset] = {}
        self.recording_names: list[str] = []
        self.summary: dict[str, Any] = {}
        self._cache_file: Path | None = None
        self._cache_key: str | None = None
        self._input_files: list[Path] | None = None
        self._loaded: dict[str, np.ndarray] | None = None  # arrays build_cache(keep=True) verified or built
        self._summary: dict[str, Any] | None = None  # what build_cache last returned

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

    def data_identity(self) -> dict[str, Any]:
        """What a model trained or evaluated on: dataset, root, preprocessing and split settings,
        cache entry. Stored in every checkpoint (`state_dict`) and in metrics.json."""
        settings = self.preprocess.to_dict()
        split = {key: settings.pop(key) for key in SPLIT_SETTINGS}
        return {
            "dataset": self.dataset_name,
            "root": str(self.data_root),
            "preprocess": settings,
            "split": {key: list(v) if isinstance(v, tuple) else v for key, v in split.items()},
            "cache_key": self.cache_file().stem,
        }

    def state_dict(self) -> dict[str, Any]:
        """Checkpoint state: the data identity (plain types, loadable with weights_only=True)."""
        return {DATA_IDENTITY_KEY: self.data_identity()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Nothing to restore on resume: the data come from the config."""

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

    def prepare_data(self) -> None:
        self.build_cache()

    def setup(self, stage: str | None = None) -> None:
        if self.arrays is not None:
            return
        if self._loaded is None:
            self.build_cache(keep=True)
        assert self._loaded is not None
        path = self.cache_file()
        self.arrays, self._loaded = self._loaded, None
        self.recording_names = [str(n) for n in self.arrays["recording_names"]]
        self.summary = self._entry_summary(path, self.arrays, self.cache_entry_key())
        self.summary["cache_file"] = str(path)
        self.datasets = {split: self._dataset(split) for split in SPLIT_NAMES}

    def _dataset(self, split: str) -> TrajectoryDataset:
        assert self.arrays is not None
        ids = np.flatnonzero(self.arrays["smp_split"] == SPLIT_NAMES.index(split))
        if self.limit_samples is not None and ids.shape[0] > self.limit_samples:
            rng = np.random.default_rng(0)
            ids = np.sort(rng.choice(ids, self.limit_samples, replace=False))
        return TrajectoryDataset(self.arrays, split, ids)

    def _sampler(self, dataset: TrajectoryDataset, shuffle: bool) -> Sampler[int] | None:
        """Train: (seed, epoch)-determined shuffle (resuming mid-epoch: without the batches the
        interrupted run trained on, one process only). Eval under DDP: unpadded shards."""
        if shuffle:
            if self.sampler == "group_target":
                groups = dataset.arrays["smp_target"][dataset.sample_ids]
                sampler: EpochShuffleSampler = GroupedShuffleSampler(groups, self.shuffle_seed)
            else:
                sampler = EpochShuffleSampler(len(dataset), self.shuffle_seed)
            epoch, batches = consumed_batches(self.trainer)
            if batches and self.trainer is not None and self.trainer.world_size > 1:
                warnings.warn(
                    "resuming mid-epoch under DDP: the interrupted epoch restarts from its first batch "
                    "(exact mid-epoch resume needs one process)",
                    stacklevel=2,
                )
                return sampler
            return ResumeSampler(sampler, epoch, batches * self.batch_size) if batches else sampler
        trainer = self.trainer
        if trainer is not None and trainer.world_size > 1:
            return ShardSampler(dataset, trainer.global_rank, trainer.world_size)
        return None

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        if not self.datasets:
            self.setup()
        dataset = self.datasets[split]
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=self._sampler(dataset, shuffle),
            num_workers=self.num_workers,
            collate_fn=collate_batch,
            pin_memory=self.pin_memory,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        loader = self._loader("train", shuffle=True)
        if len(loader.dataset) == 0:
            root = self.root if self.root is not None else self.default_root()
            raise EmptySplitError(
                root,
                "training samples",
                found=f"none: preprocess.split = {list(self.preprocess.split)} (train : val : test) "
                "gives the train split nothing",
                hint="a split without a train share, as data=highd_sim_eval's, is for epn-eval",
            )
        return loader

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader("test", shuffle=False)


class NGSIMDataModule(TrajectoryDataModule):
    """NGSIM (US-101, I-80); default root: the bundled SIMULATED NGSIM-format sample."""

    dataset_name: ClassVar[str] = "ngsim"

    def raw_files(self, root: Path) -> list[Path]:
        from epn_lightning.data.ngsim import ngsim_raw_files

        return ngsim_raw_files(root)

    def read_recordings(self, files: list[Path]) -> list[Recording]:
        from epn_lightning.data.ngsim import read_ngsim_files

        return read_ngsim_files(files)


class HighDDataModule(TrajectoryDataModule):
    """highD; default root: the bundled SIMULATED highD-format sample."""

    dataset_name: ClassVar[str] = "highd"

    def raw_files(self, root: Path) -> list[Path]:
        from epn_lightning.data.highd import highd_raw_files

        return highd_raw_files(root)

    def read_recordings(self, files: list[Path]) -> list[Recording]:
        from epn_lightning.data.highd import read_highd_files

        return read_highd_files(files, self.preprocess.sample_rate_hz)


class InMemoryDataModule(TrajectoryDataModule):
    """Datamodule over canonical `Recording`s built in memory (tests, synthetic benchmarks).

    The cache key hashes the recordings' contents, so changed tables never reuse a cache.
    """

    dataset_name: ClassVar[str] = "memory"

    def __init__(self, recordings: list[Recording], cache_dir: str, **kwargs: Any) -> None:
        super().__init__(root=None, cache_dir=cache_dir, **kwargs)
        self.recordings = list(recordings)

    def default_root(self) -> Path:
        return Path(".")

    def raw_files(self, root: Path) -> list[Path]:
        return []

    def input_fingerprint(self) -> str:
        parts = [
            f"{r.name}:{r.frame_rate}:{int(pd.util.hash_pandas_object(r.tracks, index=False).sum())}"
            for r in self.recordings
        ]
        return ";".join(parts)

    def read_recordings(self, files: list[Path]) -> list[Recording]:
        return self.recordings
