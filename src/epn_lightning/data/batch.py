"""The batch structure every datamodule yields and every model consumes.

All coordinates are metres in the canonical frame (x lateral, y longitudinal along travel),
relative to the target vehicle's position at the current time t. B = samples in the batch,
N = neighbours over the whole batch (the ego included), Th = history_steps (15),
Tf = future_steps (25), H x W = neighbour grid (longitudinal x lateral, 25 x 5).
A grid cell is a flat index `row * W + col` with row 0 the rearmost, col 0 the leftmost.
"""

from dataclasses import dataclass, fields

import torch


@dataclass
class TrajectoryBatch:
    hist: torch.Tensor  # (B, Th, 2) target positions t-Th+1 .. t; hist[:, -1] == 0
    hist_speed: torch.Tensor  # (B, Th) target speed, m/s
    hist_accel: torch.Tensor  # (B, Th) target acceleration, m/s²
    fut: torch.Tensor  # (B, Tf, 2) target ground-truth future t+1 .. t+Tf
    nbr_hist: torch.Tensor  # (N, Th, 2) neighbour positions (relative to the target at t)
    nbr_speed: torch.Tensor  # (N, Th)
    nbr_accel: torch.Tensor  # (N, Th)
    nbr_valid: torch.Tensor  # (N, Th) bool: False where the neighbour was not yet observed
    nbr_sample: torch.Tensor  # (N,) int64 index of the sample (0..B-1) each neighbour belongs to
    nbr_cell: torch.Tensor  # (N,) int64 flat grid cell of each neighbour
    plan: torch.Tensor  # (B, Tf, 2) ego's planned trajectory (its ground-truth future)
    ego_cell: torch.Tensor  # (B,) int64 flat grid cell of the ego vehicle
    lat_label: torch.Tensor  # (B,) int64 0 keep, 1 left change, 2 right change
    lon_label: torch.Tensor  # (B,) int64 0 normal, 1 braking
    recording: torch.Tensor  # (B,) int64 index into the dataset's recording names
    target_id: torch.Tensor  # (B,) int64 target vehicle id
    ego_id: torch.Tensor  # (B,) int64 ego vehicle id
    frame: torch.Tensor  # (B,) int64 raw frame number of time t
    relation: torch.Tensor  # (B,) int64 target's relation to the ego (data/relations.py): 0 follower,
    # 1 leader, 2 side, 3 other
    ego_hist: torch.Tensor  # (B, Th, 2) ego positions t-Th+1 .. t (relative to the target at t); steps
    # before the ego's first observation repeat its first observed position
    ego_speed: torch.Tensor  # (B,) ego speed at t, m/s

    @property
    def batch_size(self) -> int:
        return self.hist.shape[0]  # not int(): under torch.export it stays a symbolic size

    def to(self, device: torch.device | str) -> "TrajectoryBatch":
        """Move every tensor to `device` (Lightning calls this through transfer_batch_to_device)."""
        return type(self)(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def pin_memory(self) -> "TrajectoryBatch":
        """Page-locked copy (the DataLoader calls this when `pin_memory=True`)."""
        return type(self)(**{f.name: getattr(self, f.name).pin_memory() for f in fields(self)})

    def select(self, index: torch.Tensor) -> "TrajectoryBatch":
        """The sub-batch of samples `index` (B',), neighbours re-indexed accordingly."""
        keep = torch.zeros(self.batch_size, dtype=torch.bool, device=self.hist.device)
        keep[index] = True
        remap = torch.full((self.batch_size,), -1, dtype=torch.int64, device=self.hist.device)
        remap[index] = torch.arange(index.numel(), device=self.hist.device)
        nbr_keep = keep[self.nbr_sample]
        values = {}
        for f in fields(self):
            tensor = getattr(self, f.name)
            values[f.name] = tensor[nbr_keep] if f.name.startswith("nbr_") else tensor[index]
        values["nbr_sample"] = remap[self.nbr_sample[nbr_keep]]
        return type(self)(**values)

    @classmethod
    def concat(cls, batches: "list[TrajectoryBatch]") -> "TrajectoryBatch":
        """The samples of `batches` one batch after another, each batch's neighbours re-indexed
        to their samples' new positions. `recording` keeps each batch's own index (into its own
        dataset's recording names)."""
        starts = torch.tensor([0, *[b.batch_size for b in batches[:-1]]]).cumsum(0)  # (len,)
        values = {f.name: torch.cat([getattr(b, f.name) for b in batches]) for f in fields(cls)}
        values["nbr_sample"] = torch.cat(
            [b.nbr_sample + int(start) for b, start in zip(batches, starts, strict=True)]
        )
        return cls(**values)

    def repeat(self, times: int) -> "TrajectoryBatch":
        """`times` copies of the batch one after another: sample b of copy c is sample c * B + b,
        its neighbours re-indexed accordingly."""
        values = {}
        for f in fields(self):
            tensor = getattr(self, f.name)
            values[f.name] = tensor.repeat(times, *([1] * (tensor.dim() - 1)))
        copies = torch.arange(times, device=self.nbr_sample.device)  # (times,)
        offset = copies.repeat_interleave(self.nbr_sample.shape[0]) * self.batch_size  # (times * N,)
        values["nbr_sample"] = values["nbr_sample"] + offset
        return type(self)(**values)


@dataclass
class WhatIfBatch(TrajectoryBatch):
    """A batch that shows the model a what-if ego plan in `plan` (plans.apply_plan: the test split
    under `plan=...`), with the ego's recorded future beside it."""

    recorded_plan: torch.Tensor  # (B, Tf, 2) the ego's recorded future

    @classmethod
    def showing(cls, batch: TrajectoryBatch, plan: torch.Tensor) -> "WhatIfBatch":
        """`batch` (under its recorded plan) showing `plan` (B, Tf, 2) instead."""
        values = {f.name: getattr(batch, f.name) for f in fields(TrajectoryBatch)}
        return cls(**{**values, "plan": plan, "recorded_plan": batch.plan})

    def recorded(self) -> TrajectoryBatch:
        """The same samples under the recorded plan."""
        values = {f.name: getattr(self, f.name) for f in fields(TrajectoryBatch)}
        return TrajectoryBatch(**{**values, "plan": self.recorded_plan})
