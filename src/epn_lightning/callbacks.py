"""Lightning callbacks of the project."""

import random

import lightning.pytorch as pl
import numpy as np
import torch


class EpochSeed(pl.Callback):
    """Reseed every RNG at the start of each training, validation and test epoch.

    The seed is a function of (seed, epoch, stage, rank). Lightning checkpoints do not carry
    RNG states, so without this a run resumed from `last.ckpt` would draw different CVAE noise
    than an uninterrupted run; it also makes evaluation draw the same k latent samples however
    much randomness ran before it.
    """

    STAGES = ("train", "val", "test")

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)

    def epoch_seed(self, epoch: int, stage: str, rank: int) -> int:
        return (self.seed * 1_000_003 + epoch * 7_919 + self.STAGES.index(stage) * 101 + rank) % (2**31 - 1)

    def reseed(self, trainer: pl.Trainer, stage: str) -> None:
        value = self.epoch_seed(trainer.current_epoch, stage, trainer.global_rank)
        random.seed(value)
        np.random.seed(value)
        torch.manual_seed(value)

    def on_train_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self.reseed(trainer, "train")

    def on_validation_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self.reseed(trainer, "val")

    def on_test_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self.reseed(trainer, "test")
