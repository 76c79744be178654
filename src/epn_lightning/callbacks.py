"""Lightning callbacks of the project."""

import random

import lightning.pytorch as pl
import numpy as np
import torch


class EpochSeed(pl.Callback):
    """Reseed every RNG at the start of each training epoch from (seed, epoch).

    Lightning checkpoints do not carry RNG states, so without this a run resumed from
    `last.ckpt` would draw different shuffles and CVAE noise than an uninterrupted run.
    """

    def __init__(self, seed: int) -> None:
        self.seed = int(seed)

    def epoch_seed(self, epoch: int, rank: int) -> int:
        return (self.seed * 1_000_003 + epoch * 7_919 + rank) % (2**31 - 1)

    def on_train_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        value = self.epoch_seed(trainer.current_epoch, trainer.global_rank)
        random.seed(value)
        np.random.seed(value)
        torch.manual_seed(value)
