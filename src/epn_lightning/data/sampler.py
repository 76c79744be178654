"""Samplers whose order depends only on (seed, epoch) and that never pad under DDP."""

from collections.abc import Iterator

import numpy as np
import torch
from torch.utils.data import Dataset, DistributedSampler, Sampler


class EpochShuffleSampler(Sampler[int]):
    """A permutation of range(n) drawn from (seed, epoch); Lightning calls `set_epoch`.

    Unlike RandomSampler (which draws from the global RNG when its iterator is created), a run
    resumed from a checkpoint sees exactly the shuffles of an uninterrupted run.
    """

    def __init__(self, num_samples: int, seed: int = 0) -> None:
        self.num_samples = int(num_samples)
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self) -> Iterator[int]:
        generator = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        return iter(torch.randperm(self.num_samples, generator=generator).tolist())


class ShardSampler(DistributedSampler):
    """Rank `rank` of `world` gets every world-th index in order, without padding.

    Lightning's default DistributedSampler pads the last batch with repeated samples, which
    would count some test samples twice; with this, DDP metrics equal one-process metrics.
    (A DistributedSampler subclass, so Lightning does not wrap it again.)
    """

    def __init__(self, dataset: Dataset, rank: int, world: int) -> None:
        super().__init__(dataset, num_replicas=world, rank=rank, shuffle=False)
        self.indices = list(range(rank, len(dataset), int(world)))  # type: ignore[arg-type]

    def __len__(self) -> int:
        return len(self.indices)

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)


class GroupedShuffleSampler(EpochShuffleSampler):
    """Like EpochShuffleSampler, but the samples of one group (e.g. one target row: a target at
    one time step, selected by several egos) come out next to each other.

    The groups are visited in an order drawn from (seed, epoch), and each group's samples in a
    random order too, so a batch holds a few whole groups. The model encodes a target row's
    histories once per batch, so grouping makes batches cheaper; they are less independent.
    """

    def __init__(self, groups: np.ndarray, seed: int = 0) -> None:
        super().__init__(len(groups), seed)
        _, self.group_index = np.unique(np.asarray(groups), return_inverse=True)  # (n,) in 0..G-1

    def __iter__(self) -> Iterator[int]:
        generator = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
        n_groups = int(self.group_index.max()) + 1 if self.num_samples else 0
        group_rank = torch.randperm(n_groups, generator=generator).numpy()  # (G,)
        tie_break = torch.randperm(self.num_samples, generator=generator).numpy()  # (n,)
        order = np.lexsort((tie_break, group_rank[self.group_index]))  # by group rank, then tie_break
        return iter(order.tolist())
