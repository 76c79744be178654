"""Lightning DataModules: raw recordings -> cached sample arrays -> TrajectoryBatch loaders.

The raw files and their cache are CachedSamples' (data/cached_samples.py); `data.preprocess` is
coerced and checked by data/preprocess_settings.py.
"""

import logging
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import lightning.pytorch as pl
import numpy as np
import pandas as pd
from omegaconf import DictConfig
from torch.utils.data import DataLoader, Sampler

from epn_lightning.conf_path import yaml_defaults
from epn_lightning.data.cached_samples import CachedSamples, SmallSplitWarning, bundled_root
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.counterfactual_mix import MixedSamples, check_mix_roots, counterfactual_parts
from epn_lightning.data.dataset import TrajectoryDataset, collate_batch
from epn_lightning.data.pairing import world_datamodule
from epn_lightning.data.preprocess_settings import as_preprocess_config, validate_preprocess
from epn_lightning.data.resume import ResumeSampler, consumed_batches
from epn_lightning.data.sampler import EpochShuffleSampler, GroupedShuffleSampler, ShardSampler
from epn_lightning.data.schema import Recording
from epn_lightning.data.split import SPLIT_NAMES
from epn_lightning.errors import ConfigValueError, EmptySplitError, choice_text
from epn_lightning.plans import PLANS, WithPlan

__all__ = [
    "DATA_IDENTITY_KEY",
    "SPLIT_SETTINGS",
    "TRAIN_SAMPLERS",
    "HighDDataModule",
    "InMemoryDataModule",
    "NGSIMDataModule",
    "SmallSplitWarning",
    "TrajectoryDataModule",
    "as_preprocess_config",
    "bundled_root",
    "validate_preprocess",
]

TRAIN_SAMPLERS: tuple[str, ...] = ("shuffle", "group_target")
"""Training orders: a plain shuffle, or a shuffle that keeps the samples of one target row together."""

DATA_IDENTITY_KEY = "epn_data_identity"
"""Key of `TrajectoryDataModule.data_identity()` in the datamodule's checkpoint state."""
SPLIT_SETTINGS: tuple[str, ...] = ("split", "split_seed", "split_by")
"""Preprocessing settings that choose the split, not the samples' content."""


log = logging.getLogger(__name__)

_DATA = yaml_defaults("data/_base.yaml")
"""The datamodule settings' defaults: conf/data/_base.yaml (the one place they are written)."""


class TrajectoryDataModule(CachedSamples, pl.LightningDataModule):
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
        test_plan: str = "recorded",
        counterfactual_mix: Sequence[str] = (),
        counterfactual_repeat: int = _DATA["counterfactual_repeat"],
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
        if test_plan not in PLANS:
            raise ConfigValueError("plan", f"an ego plan of the test pass: {choice_text(PLANS)}", test_plan)
        self.test_plan = test_plan
        self.counterfactual_mix = check_mix_roots(counterfactual_mix, counterfactual_repeat)
        self.counterfactual_repeat = int(counterfactual_repeat)
        self.arrays: dict[str, np.ndarray] | None = None
        self.datasets: dict[str, TrajectoryDataset | MixedSamples] = {}
        self.recording_names: list[str] = []
        self.summary: dict[str, Any] = {}
        self._cache_file: Path | None = None
        self._cache_key: str | None = None
        self._input_files: list[Path] | None = None
        self._loaded: dict[str, np.ndarray] | None = None  # arrays build_cache(keep=True) verified or built
        self._summary: dict[str, Any] | None = None  # what build_cache last returned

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
            **self._mix_identity(),
        }

    def _mix_identity(self) -> dict[str, Any]:
        """The counterfactual mix of the training split, when there is one (else nothing, so an
        identity without a mix is what it was before the mix existed)."""
        if not self.counterfactual_mix:
            return {}
        roots = [str(root) for root in self.counterfactual_mix]
        return {"counterfactual_mix": {"roots": roots, "repeat": self.counterfactual_repeat}}

    def state_dict(self) -> dict[str, Any]:
        """Checkpoint state: the data identity (plain types, loadable with weights_only=True)."""
        return {DATA_IDENTITY_KEY: self.data_identity()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Nothing to restore on resume: the data come from the config."""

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
        if self.counterfactual_mix:
            self.datasets["train"] = self._mixed_train()

    def _mixed_train(self) -> MixedSamples:
        """The train split followed by the scene samples of every `counterfactual_mix` root's
        worlds, those `counterfactual_repeat` times (data/counterfactual_mix.py)."""
        parts = [
            part
            for root in self.counterfactual_mix
            for part in counterfactual_parts(root, self._world_arrays)
        ]
        train = self.datasets["train"]
        assert isinstance(train, TrajectoryDataset)
        mixed = MixedSamples(
            [train, *[p.dataset for p in parts]], [1] + [self.counterfactual_repeat] * len(parts)
        )
        scenes = {f"{p.root}/{p.world}": len(p.dataset) for p in parts}
        self.summary["counterfactual_mix"] = {
            "repeat": self.counterfactual_repeat,
            "samples": scenes,
            "train_samples_per_epoch": len(mixed),
        }
        log.info(
            "training split: %d samples and %d counterfactual scene samples x %d from %d root(s)",
            len(train),
            sum(scenes.values()),
            self.counterfactual_repeat,
            len(self.counterfactual_mix),
        )
        return mixed

    def _world_arrays(self, world: Path) -> dict[str, np.ndarray]:
        """Every sample of the world directory `world`, with this datamodule's preprocessing."""
        arrays = world_datamodule(self, world).arrays
        assert arrays is not None
        return arrays

    def _dataset(self, split: str) -> TrajectoryDataset:
        assert self.arrays is not None
        ids = np.flatnonzero(self.arrays["smp_split"] == SPLIT_NAMES.index(split))
        if self.limit_samples is not None and ids.shape[0] > self.limit_samples:
            rng = np.random.default_rng(0)
            ids = np.sort(rng.choice(ids, self.limit_samples, replace=False))
        return TrajectoryDataset(self.arrays, split, ids)

    def _sampler(self, dataset: TrajectoryDataset | MixedSamples, shuffle: bool) -> Sampler[int] | None:
        """Train: (seed, epoch)-determined shuffle (resuming mid-epoch: without the batches the
        interrupted run trained on, one process only). Eval under DDP: unpadded shards."""
        if shuffle:
            if self.sampler == "group_target":
                sampler: EpochShuffleSampler = GroupedShuffleSampler(dataset.groups(), self.shuffle_seed)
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

    def _loader(self, split: str, shuffle: bool, plan: str = "recorded") -> DataLoader:
        """The split's loader; under a `plan` other than recorded its batches show the model that
        plan, the recorded one kept beside it (plans.WithPlan)."""
        if not self.datasets:
            self.setup()
        dataset = self.datasets[split]
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            sampler=self._sampler(dataset, shuffle),
            num_workers=self.num_workers,
            collate_fn=collate_batch
            if plan == "recorded"
            else WithPlan(plan, self.preprocess.sample_rate_hz),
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
        """The test split under `test_plan` (the config's `plan`)."""
        return self._loader("test", shuffle=False, plan=self.test_plan)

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
