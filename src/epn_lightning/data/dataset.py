"""Dataset of one split: batches gathered from the flat index arrays by index arithmetic."""

import json

import numpy as np
import torch
from torch.utils.data import Dataset

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.split import SPLIT_NAMES


def collate_batch(batch: TrajectoryBatch) -> TrajectoryBatch:
    """Identity collate: `__getitems__` already returns the whole batch."""
    return batch


def expand_csr(ptr: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owner (N,), entry (N,)): for each key k, the entries ptr[k] .. ptr[k+1]-1 and its position."""
    first, counts = ptr[keys], ptr[keys + 1] - ptr[keys]
    total = int(counts.sum())
    owner = np.repeat(np.arange(keys.shape[0]), counts)
    entry = np.repeat(first, counts) + np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return owner, entry


class TrajectoryDataset(Dataset[TrajectoryBatch]):
    """The samples of one split (`train`, `val`, `test`) of a preprocessed array set."""

    def __init__(
        self, arrays: dict[str, np.ndarray], split: str, sample_ids: np.ndarray | None = None
    ) -> None:
        if split not in SPLIT_NAMES:
            raise ValueError(f"split must be one of {SPLIT_NAMES}, got {split!r}")
        self.arrays = arrays
        self.split = split
        settings = json.loads(str(arrays["preprocess_json"]))
        self.history_steps = int(settings["history_steps"])
        self.future_steps = int(settings["future_steps"])
        self.sample_rate_hz = float(settings["sample_rate_hz"])
        if sample_ids is None:
            sample_ids = np.flatnonzero(arrays["smp_split"] == SPLIT_NAMES.index(split))
        self.sample_ids = np.asarray(sample_ids, dtype=np.int64)
        self._hist_offsets = np.arange(-self.history_steps + 1, 1)  # (Th,)
        self._fut_offsets = np.arange(1, self.future_steps + 1)  # (Tf,)

    def __len__(self) -> int:
        return int(self.sample_ids.shape[0])

    def groups(self) -> np.ndarray:
        """(n,) the target row of each sample: the samples of one target at one time (one per
        ego) share it (GroupedShuffleSampler)."""
        return self.arrays["smp_target"][self.sample_ids].astype(np.int64)

    def __getitem__(self, index: int) -> TrajectoryBatch:
        return self.__getitems__([index])

    def __getitems__(self, indices: list[int]) -> TrajectoryBatch:
        a = self.arrays
        ids = np.take(self.sample_ids, np.asarray(indices, dtype=np.int64))  # (B,)
        target = np.take(a["smp_target"], ids).astype(np.int64)  # (B,)
        ego = np.take(a["smp_ego"], ids).astype(np.int64)  # (B,)
        pos, speed, accel = a["row_pos"], a["row_speed"], a["row_accel"]
        origin = np.take(pos, target, axis=0)  # (B, 2)
        hist_rows = target[:, None] + self._hist_offsets[None, :]  # (B, Th)
        fut_rows = target[:, None] + self._fut_offsets[None, :]  # (B, Tf)
        plan_rows = ego[:, None] + self._fut_offsets[None, :]  # (B, Tf)
        owner, entry = expand_csr(a["nbr_ptr"], target)  # (N,), (N,)
        nbr = np.take(a["nbr_row"], entry).astype(np.int64)  # (N,)
        start = np.take(a["row_track_start"], nbr)  # (N,)
        nbr_rows = nbr[:, None] + self._hist_offsets[None, :]  # (N, Th)
        valid = nbr_rows >= start[:, None]  # (N, Th)
        nbr_rows = np.maximum(nbr_rows, start[:, None])
        nbr_pos = np.take(pos, nbr_rows, axis=0) - np.take(origin, owner, axis=0)[:, None, :]  # (N, Th, 2)
        nbr_pos *= valid[..., None]
        ego_rows = np.maximum(
            ego[:, None] + self._hist_offsets[None, :], np.take(a["row_track_start"], ego)[:, None]
        )
        return TrajectoryBatch(
            hist=torch.from_numpy(np.take(pos, hist_rows, axis=0) - origin[:, None, :]),
            hist_speed=torch.from_numpy(np.take(speed, hist_rows)),
            hist_accel=torch.from_numpy(np.take(accel, hist_rows)),
            fut=torch.from_numpy(np.take(pos, fut_rows, axis=0) - origin[:, None, :]),
            nbr_hist=torch.from_numpy(nbr_pos),
            nbr_speed=torch.from_numpy(np.take(speed, nbr_rows) * valid),
            nbr_accel=torch.from_numpy(np.take(accel, nbr_rows) * valid),
            nbr_valid=torch.from_numpy(valid),
            nbr_sample=torch.from_numpy(owner.astype(np.int64)),
            nbr_cell=torch.from_numpy(np.take(a["nbr_cell"], entry).astype(np.int64)),
            plan=torch.from_numpy(np.take(pos, plan_rows, axis=0) - origin[:, None, :]),
            ego_cell=torch.from_numpy(np.take(a["smp_ego_cell"], ids).astype(np.int64)),
            lat_label=torch.from_numpy(np.take(a["smp_lat"], ids).astype(np.int64)),
            lon_label=torch.from_numpy(np.take(a["smp_lon"], ids).astype(np.int64)),
            recording=torch.from_numpy(np.take(a["row_recording"], target).astype(np.int64)),
            target_id=torch.from_numpy(np.take(a["row_vehicle"], target)),
            ego_id=torch.from_numpy(np.take(a["row_vehicle"], ego)),
            frame=torch.from_numpy(np.take(a["row_frame"], target)),
            relation=torch.from_numpy(np.take(a["smp_relation"], ids).astype(np.int64)),
            ego_hist=torch.from_numpy(np.take(pos, ego_rows, axis=0) - origin[:, None, :]),
            ego_speed=torch.from_numpy(np.take(speed, ego)),
        )
