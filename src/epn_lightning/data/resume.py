"""Exact mid-epoch resume: the interrupted epoch's shuffle without the batches already trained on.

The training order is a function of (seed, epoch) (`EpochShuffleSampler`), so a run resumed from
a mid-epoch checkpoint can skip exactly what the interrupted run consumed and see the same
batches as an uninterrupted one.
"""

from collections.abc import Iterator

import lightning.pytorch as pl
from torch.utils.data import Sampler

from epn_lightning.data.sampler import EpochShuffleSampler


class ResumeSampler(Sampler[int]):
    """`inner`'s order; in epoch `resume_epoch` (its first pass only) without the first `skip`
    indices. Its length stays len(inner), so Lightning counts the epoch's batches as before."""

    def __init__(self, inner: EpochShuffleSampler, resume_epoch: int, skip: int) -> None:
        self.inner = inner
        self.resume_epoch = int(resume_epoch)
        self.skip = int(skip)

    def set_epoch(self, epoch: int) -> None:
        self.inner.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.inner)

    def __iter__(self) -> Iterator[int]:
        skip = self.skip if self.inner.epoch == self.resume_epoch else 0
        self.skip = 0  # only the interrupted epoch is shortened
        order = iter(self.inner)
        for _ in range(skip):
            next(order, None)
        yield from order


def consumed_batches(trainer: pl.Trainer | None) -> tuple[int, int]:
    """(epoch, batches of it already trained) when `trainer` resumes mid-epoch; (0, 0) otherwise."""
    if trainer is None:
        return 0, 0
    fit_loop = trainer.fit_loop
    ready = fit_loop.epoch_loop.batch_progress.current.ready
    if not fit_loop.restarting or ready == 0:
        return 0, 0
    return trainer.current_epoch, int(ready)
