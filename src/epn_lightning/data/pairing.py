"""Pairs of samples across the worlds of a counterfactual root (data/counterfactual.py).

The factual samples are those of the evaluated split of the evaluation's datamodule (its
split settings and `limit_samples` decide which exist); each intervention's world is read by a
datamodule of the same class and preprocessing that keeps every sample, so a counterfactual
sample belongs to the split of its factual partner. A factual sample is kept when its
(recording, frame, ego_id) is a manifest scene of the intervention, and paired with the sample
of the same (recording, frame, ego_id, target_id) in that world.
"""

import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import torch

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.counterfactual import MANIFEST, Manifest, world_root
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.errors import DataFormatError
from epn_lightning.errors import UserError

if TYPE_CHECKING:  # the datamodule imports this module's users
    from epn_lightning.data.datamodule import TrajectoryDataModule

SCENE_KEY: tuple[str, ...] = ("recording", "frame", "ego_id")
PAIR_KEY: tuple[str, ...] = (*SCENE_KEY, "target_id")
_DIRECTION = re.compile(r"^(.+)_(upper|lower)$")
"""highD's direction-recordings `XX_upper` / `XX_lower` (data/highd.py) are scenes of file `XX`."""


class CounterfactualMismatchError(UserError, ValueError):
    """A world whose samples of a scene differ from F/'s before or at the scene's time t."""


def file_recording(name: str) -> str:
    """The recording a manifest names for a reader's recording: `01` for highD `01_upper`, else
    the name itself."""
    match = _DIRECTION.match(name)
    return match[1] if match else name


def sample_keys(arrays: dict[str, np.ndarray], ids: np.ndarray) -> pd.DataFrame:
    """PAIR_KEY of samples `ids` (S,) and `sample` (the id), one row each, in `ids` order."""
    target = arrays["smp_target"][ids].astype(np.int64)  # (S,)
    ego = arrays["smp_ego"][ids].astype(np.int64)  # (S,)
    names = np.asarray([str(n) for n in arrays["recording_names"]], dtype=object)
    return pd.DataFrame(
        {
            "recording": names[arrays["row_recording"][target].astype(np.int64)],
            "frame": arrays["row_frame"][target].astype(np.int64),
            "ego_id": arrays["row_vehicle"][ego].astype(np.int64),
            "target_id": arrays["row_vehicle"][target].astype(np.int64),
            "sample": np.asarray(ids, dtype=np.int64),
        }
    )


def check_recordings(manifest: Manifest, recording_names: list[str]) -> None:
    """Every manifest recording is one of F/'s (by reader name or file name); DataFormatError
    naming the manifest line otherwise."""
    known = set(recording_names) | {file_recording(n) for n in recording_names}
    for row, name in enumerate(manifest.table["recording"].astype(str)):
        if name not in known:
            raise DataFormatError(
                Path(manifest.root) / MANIFEST,
                f"a recording of {Path(manifest.root) / 'F'} ({', '.join(sorted(known))})",
                line=row + 2,
                column="recording",
                found=name,
            )


def scene_samples(keys: pd.DataFrame, scenes: pd.DataFrame) -> pd.DataFrame:
    """The rows of `keys` (sample_keys) whose (recording, frame, ego_id) is a row of `scenes`
    (manifest rows), with the scene's `scene` column; a manifest recording matches a reader's
    recording of that name or of that file (file_recording)."""
    wanted = scenes[["scene", *SCENE_KEY]].astype({"recording": str})
    by_name = keys.merge(wanted, on=list(SCENE_KEY))
    by_file = keys.assign(file=keys["recording"].map(file_recording)).merge(
        wanted.rename(columns={"recording": "file"}), on=["file", "frame", "ego_id"]
    )
    found = pd.concat([by_name, by_file.drop(columns="file")], ignore_index=True)
    return found.drop_duplicates(subset=["sample"]).sort_values("sample", ignore_index=True)


def world_datamodule(datamodule: "TrajectoryDataModule", world: Path) -> "TrajectoryDataModule":
    """A datamodule of `datamodule`'s class and preprocessing on the world directory `world`,
    every sample in its test split (set up)."""
    preprocess = replace(datamodule.preprocess, split=(0.0, 0.0, 1.0), split_by="vehicle")
    other = type(datamodule)(
        root=str(world),
        cache_dir=str(datamodule.cache_dir),
        batch_size=datamodule.batch_size,
        preprocess=preprocess,
    )
    other.setup("test")
    return other


@dataclass
class Pairs:
    """Paired samples of one intervention, row i of each dataset the same target at t."""

    factual: TrajectoryDataset
    counterfactual: TrajectoryDataset
    keys: pd.DataFrame  # PAIR_KEY and `scene` of each pair, in pair order
    world: Path  # the intervention's world directory
    unpaired: int  # factual samples of a scene without a partner in the world

    def __len__(self) -> int:
        return len(self.keys)


def pair_samples(
    factual: TrajectoryDataset, world_arrays: dict[str, np.ndarray], scenes: pd.DataFrame, world: Path
) -> Pairs:
    """Pairs of the factual split's samples of `scenes` and their partners in `world_arrays`."""
    mine = scene_samples(sample_keys(factual.arrays, factual.sample_ids), scenes)
    every = np.arange(world_arrays["smp_target"].shape[0])
    theirs = sample_keys(world_arrays, every).rename(columns={"sample": "partner"})
    paired = mine.merge(theirs, on=list(PAIR_KEY), validate="one_to_one")
    return Pairs(
        factual=TrajectoryDataset(factual.arrays, "test", paired["sample"].to_numpy()),
        counterfactual=TrajectoryDataset(world_arrays, "test", paired["partner"].to_numpy()),
        keys=paired[["scene", *PAIR_KEY]].reset_index(drop=True),
        world=world,
        unpaired=len(mine) - len(paired),
    )


def intervention_pairs(
    datamodule: "TrajectoryDataModule", manifest: Manifest, intervention: str, split: str = "test"
) -> Pairs:
    """The pairs of `intervention`'s scenes in the evaluated `split` of `datamodule` (set up)."""
    world = world_root(manifest.root, intervention)
    other = world_datamodule(datamodule, world)
    assert other.arrays is not None
    return pair_samples(datamodule.datasets[split], other.arrays, manifest.scenes(intervention), world)


HISTORY_FIELDS: tuple[str, ...] = ("hist", "hist_speed", "hist_accel", "ego_hist", "ego_speed", "ego_cell")
NEIGHBOUR_FIELDS: tuple[str, ...] = ("nbr_hist", "nbr_speed", "nbr_accel", "nbr_valid", "nbr_cell")


FIELD_TEXT: dict[str, str] = {
    "hist": "the target's positions",
    "hist_speed": "the target's speeds",
    "hist_accel": "the target's accelerations",
    "ego_hist": "the ego's positions",
    "ego_speed": "the ego's speed at t",
    "ego_cell": "the ego's grid cell",
    "nbr_count": "the number of neighbours",
    "nbr_hist": "the neighbours' positions",
    "nbr_speed": "the neighbours' speeds",
    "nbr_accel": "the neighbours' accelerations",
    "nbr_valid": "the neighbours' observed steps",
    "nbr_cell": "the neighbours' grid cells",
}
"""What each compared field of a pair's samples is, for the error."""


def differing_fields(factual: TrajectoryBatch, counterfactual: TrajectoryBatch) -> dict[str, torch.Tensor]:
    """Field name (FIELD_TEXT) -> (B,) bool: the pairs whose samples differ there (history up to
    t, the ego's history, the neighbours)."""
    b = factual.batch_size
    found = {}
    for name in HISTORY_FIELDS:
        a, c = getattr(factual, name), getattr(counterfactual, name)
        found[name] = (a != c).reshape(b, -1).any(dim=1)
    counts = torch.bincount(factual.nbr_sample, minlength=b)  # (B,)
    found["nbr_count"] = counts != torch.bincount(counterfactual.nbr_sample, minlength=b)
    if not bool(found["nbr_count"].any()):  # the same neighbour entries, in the same order
        n = factual.nbr_sample.shape[0]
        for name in NEIGHBOUR_FIELDS:
            a, c = getattr(factual, name), getattr(counterfactual, name)
            entry = (a != c).reshape(n, -1).any(dim=1).long()  # (N,)
            found[name] = torch.zeros(b, dtype=torch.long).index_add_(0, factual.nbr_sample, entry) > 0
    return found


def check_same_history(
    factual: TrajectoryBatch, counterfactual: TrajectoryBatch, keys: pd.DataFrame, world: Path, smoothed: bool
) -> None:
    """CounterfactualMismatchError naming the first scene and target whose samples differ before
    or at t, and what differs; `keys` (B rows): the pairs' PAIR_KEY and scene."""
    found = differing_fields(factual, counterfactual)
    bad = torch.nonzero(torch.stack(list(found.values())).any(dim=0)).flatten()
    if bad.numel() == 0:
        return
    first = int(bad[0])
    row = keys.iloc[first]
    what = ", ".join(FIELD_TEXT[name] for name, hit in found.items() if hit[first])
    raise CounterfactualMismatchError(
        world,
        "the same rows as F/ up to and including each scene's frame t",
        found=f"scene {row['scene']} (recording {row['recording']}, frame {row['frame']}, ego "
        f"{row['ego_id']}), target {row['target_id']}: {what} up to t differ "
        f"({bad.numel()} such pairs in this batch)",
        hint="data.preprocess.kinematics=smoothed filters positions with frames after t; use "
        "kinematics=raw for counterfactual roots"
        if smoothed
        else None,
    )
