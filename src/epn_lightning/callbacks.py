"""Lightning callbacks of the project."""

import random
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.callbacks import ModelCheckpoint

from epn_lightning.checkpoints import inside_directory

CHECKPOINT_STATE_PATHS: tuple[str, ...] = ("best_model_path", "kth_best_model_path", "last_model_path")
"""ModelCheckpoint state entries that name a file (best_k_models' keys do too)."""


class BatchSeed(pl.Callback):
    """Reseed every RNG before each training, validation and test batch.

    The seed is a function of (seed, stage, epoch, batch index, rank) only, and a test batch's
    of (seed, batch index, rank): the test pass that ends `epn-train` and `epn-eval` of the same
    checkpoint with the same seed draw the same k samples. Lightning
    checkpoints do not carry RNG states, and a resumed run draws from the global RNG in other
    places than an uninterrupted one (e.g. when dataloader iterators are created); reseeding per
    batch makes the CVAE noise of every batch, and the k latent samples of every evaluation, the
    same whatever ran before.
    """

    STAGES = ("train", "val", "test")

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)

    def batch_seed(self, stage: str, epoch: int, batch_idx: int, rank: int) -> int:
        parts = (self.seed, self.STAGES.index(stage), epoch, batch_idx, rank)
        value = 0
        for part in parts:
            value = (value * 1_000_003 + part) % (2**31 - 1)
        return value

    def reseed(self, trainer: pl.Trainer, stage: str, batch_idx: int) -> None:
        epoch = 0 if stage == "test" else trainer.current_epoch
        value = self.batch_seed(stage, epoch, batch_idx, trainer.global_rank)
        random.seed(value)
        np.random.seed(value)
        torch.manual_seed(value)

    def on_train_batch_start(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch: Any, batch_idx: int
    ) -> None:
        self.reseed(trainer, "train", batch_idx)

    def on_validation_batch_start(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        self.reseed(trainer, "val", batch_idx)

    def on_test_batch_start(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        self.reseed(trainer, "test", batch_idx)


class RunCheckpoint(ModelCheckpoint):
    """ModelCheckpoint that restores only paths inside its own `dirpath`.

    On resume Lightning restores the file names of a checkpoint's ModelCheckpoint state and later
    loads the best one for testing and deletes superseded ones: a crafted last.ckpt could make a
    run unpickle or remove any file. Every named path is checked first; one outside `dirpath`
    stops the run before the first step, naming it.
    """

    def _generate_state_key(self, **kwargs: Any) -> str:
        """ModelCheckpoint's key, so checkpoints written by either class restore each other."""
        return f"{ModelCheckpoint.__qualname__}{kwargs!r}"

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if self.dirpath is not None:
            named = [state_dict.get(key) for key in CHECKPOINT_STATE_PATHS]
            named += list((state_dict.get("best_k_models") or {}).keys())
            for path in named:
                if path:
                    inside_directory(path, self.dirpath, "a checkpoint of this run")
        super().load_state_dict(state_dict)
