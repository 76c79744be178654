"""Counterfactual augmentation: the scenes of counterfactual roots joined to the training split.

A counterfactual root (data/counterfactual.py) holds the same scenes in several worlds. From each
world, F/ and every intervention's, the samples at each manifest scene's time t whose ego is the
scene's ego join the training split (`data.counterfactual_mix`). In an intervention world the
ego's future is the intervention and each target's future its simulated reaction to it, so the
model sees plans that were imposed, not only plans that were chosen because of the traffic
ahead. Each such sample appears `counterfactual_repeat` times per epoch.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.counterfactual import (
    FACTUAL_WORLD,
    MANIFEST,
    is_counterfactual_root,
    read_manifest,
    world_root,
)
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.pairing import SCENE_KEY, sample_keys, scene_samples
from epn_lightning.errors import ConfigValueError

WorldArrays = Callable[[Path], dict[str, np.ndarray]]
"""The sample arrays of one world directory (every sample of it), read with the training data's
preprocessing."""


def check_mix_roots(roots: Sequence[str] | str | None, repeat: int) -> list[Path]:
    """The mix's roots as paths, each a counterfactual root; ConfigValueError naming
    `data.counterfactual_mix` (or `data.counterfactual_repeat`) otherwise."""
    if isinstance(roots, str):
        roots = [roots]
    paths = [Path(root).expanduser() for root in roots or ()]
    for path in paths:
        if not is_counterfactual_root(path):
            raise ConfigValueError(
                "data.counterfactual_mix",
                f"counterfactual roots (directories with {MANIFEST}, as `python -m "
                "epn_lightning.sim.counterfactual --out DIR` writes)",
                str(path),
                hint=("no such directory" if not path.exists() else f"{path / MANIFEST} is missing")
                + "; `make simulate-counterfactual-train` writes two (docs/guide.md)",
            )
    if int(repeat) < 1:
        raise ConfigValueError("data.counterfactual_repeat", "an integer >= 1", repeat)
    return paths


class MixedSamples(Dataset[TrajectoryBatch]):
    """Parts of samples one after another, part p's samples `copies[p]` times over.

    Index i < copies[0] * len(parts[0]) is sample i mod len(parts[0]) of part 0, and so on. A
    batch holds the requested samples grouped by part (the order within a batch does not matter
    to a loss that averages over it). A batch's `recording` indexes `recording_names`, the
    parts' names one part after another, so that the samples of two parts never share a
    (recording, target_id, frame): the vehicle ids of two worlds are the same."""

    def __init__(self, parts: Sequence[TrajectoryDataset], copies: Sequence[int]) -> None:
        if len(parts) != len(copies) or any(int(c) < 1 for c in copies):
            raise ValueError("one copy count >= 1 per part")
        self.parts = list(parts)
        self.copies = [int(c) for c in copies]
        sizes = [len(part) * c for part, c in zip(self.parts, self.copies, strict=True)]
        self.offsets = np.cumsum([0, *sizes]).astype(np.int64)  # (P + 1,)
        self.sizes = np.asarray([len(part) for part in self.parts], dtype=np.int64)  # (P,)
        names = [[str(n) for n in part.arrays["recording_names"]] for part in self.parts]
        self.recording_names = [name for part_names in names for name in part_names]
        self.recording_offsets = np.cumsum([0, *[len(n) for n in names[:-1]]]).astype(np.int64)  # (P,)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(part (S,), position within the part (S,)) of the mixed indices `indices` (S,)."""
        if indices.size and (indices.min() < 0 or indices.max() >= len(self)):
            raise IndexError(f"sample index out of range 0..{len(self) - 1}")
        part = np.searchsorted(self.offsets, indices, side="right") - 1  # (S,)
        return part, (indices - self.offsets[part]) % self.sizes[part]

    def __getitem__(self, index: int) -> TrajectoryBatch:
        return self.__getitems__([index])

    def __getitems__(self, indices: list[int]) -> TrajectoryBatch:
        part, position = self.locate(np.asarray(indices, dtype=np.int64))
        batches = []
        for p in np.unique(part):
            batch = self.parts[p].__getitems__(position[part == p].tolist())
            batch.recording += int(self.recording_offsets[p])
            batches.append(batch)
        return batches[0] if len(batches) == 1 else TrajectoryBatch.concat(batches)

    def groups(self) -> np.ndarray:
        """(n,) group of each mixed sample: its target row, distinct per part and per copy, so
        GroupedShuffleSampler keeps one target's samples together but not a sample's copies."""
        rows = [part.groups() for part in self.parts]
        stride = 1 + max((int(r.max()) for r in rows if r.size), default=0)
        out, slot = [], 0
        for row, copies in zip(rows, self.copies, strict=True):
            for _ in range(copies):
                out.append(row + slot * stride)
                slot += 1
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class ScenePart:
    """The scene samples of one world of a counterfactual root."""

    root: Path
    world: str  # F or an intervention kind
    dataset: TrajectoryDataset


def counterfactual_parts(root: Path, world_arrays: WorldArrays) -> list[ScenePart]:
    """The scene samples of every world of `root` (F/ first, then each intervention's): the
    samples at a manifest scene's (recording, frame) whose ego is the scene's ego."""
    manifest = read_manifest(root)
    table = manifest.table
    worlds = [(FACTUAL_WORLD, table.drop_duplicates(subset=list(SCENE_KEY)))]
    worlds += [(kind, manifest.scenes(kind)) for kind in manifest.interventions]
    parts = []
    for world, scenes in worlds:
        arrays = world_arrays(world_root(root, world))
        every = np.arange(arrays["smp_target"].shape[0], dtype=np.int64)
        ids = scene_samples(sample_keys(arrays, every), scenes)["sample"].to_numpy()
        parts.append(ScenePart(Path(root), world, TrajectoryDataset(arrays, "train", ids)))
    return parts
