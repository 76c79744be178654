"""Counterfactual roots: paired worlds of the same scenes, one factual and one per intervention.

A counterfactual root (what `python -m epn_lightning.sim.counterfactual` writes) holds

    manifest.csv        one row per (scene, intervention): scene, intervention, recording, frame,
                        ego_id, and the intervention's parameters (MANIFEST_COLUMNS)
    F/                  the factual world: raw files in the dataset's own format
    <intervention>/     one world per intervention kind: the same file names and vehicle ids,
                        rows identical to F/ up to and including each scene's frame t

`recording` names the recording in every world directory: highD's file prefix (`01` for
`01_tracks.csv`; the reader names its two carriageways `01_upper` and `01_lower`, and either
name is accepted), NGSIM's file stem; `frame` is the raw frame number of the scene's time t, `ego_id` the
vehicle whose future the intervention replaced. The ordinary samples of such a root (training,
the paper-protocol test pass) are those of F/.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning.data.errors import DataFormatError

MANIFEST = "manifest.csv"
FACTUAL_WORLD = "F"
MANIFEST_COLUMNS: tuple[str, ...] = (
    "scene",
    "intervention",
    "recording",
    "frame",
    "ego_id",
    "accel_mps2",
    "lane_offset",
)
"""accel_mps2: the ego's commanded acceleration (negative = braking, 0 for a lane change);
lane_offset: +1 one lane to the left, -1 to the right, 0 for a longitudinal intervention."""
INTERVENTIONS: tuple[str, ...] = ("brake", "hard_brake", "accelerate", "left", "right")
LONGITUDINAL: tuple[str, ...] = ("brake", "hard_brake", "accelerate")


def is_counterfactual_root(root: Path) -> bool:
    return (Path(root) / MANIFEST).is_file()


def factual_root(root: Path) -> Path:
    """The directory whose raw files are `root`'s ordinary samples: F/ of a counterfactual
    root, else `root` itself."""
    return Path(root) / FACTUAL_WORLD if is_counterfactual_root(root) else Path(root)


def world_root(root: Path, world: str) -> Path:
    return Path(root) / world


@dataclass(frozen=True)
class Manifest:
    """The scenes of a counterfactual root (one row per scene and intervention)."""

    root: Path
    table: pd.DataFrame  # MANIFEST_COLUMNS

    @property
    def interventions(self) -> list[str]:
        """The intervention kinds present, in INTERVENTIONS order."""
        present = set(self.table["intervention"])
        return [kind for kind in INTERVENTIONS if kind in present]

    def scenes(self, intervention: str) -> pd.DataFrame:
        return self.table[self.table["intervention"] == intervention]


def read_manifest(root: Path) -> Manifest:
    """manifest.csv of `root`, checked: every column present, known interventions, integer
    frames and ego ids, and a world directory for F and each intervention."""
    path = Path(root) / MANIFEST
    try:
        table = pd.read_csv(path, dtype={"recording": str, "intervention": str})
    except (OSError, ValueError, UnicodeDecodeError) as error:
        raise DataFormatError(
            path, "a counterfactual manifest (CSV with a header row)", found=str(error)
        ) from error
    missing = [c for c in MANIFEST_COLUMNS if c not in table.columns]
    if missing:
        expected = f"the columns {', '.join(MANIFEST_COLUMNS)}"
        raise DataFormatError(path, expected, found=f"no column {missing[0]}")
    for row, kind in enumerate(table["intervention"]):
        if kind not in INTERVENTIONS:
            raise DataFormatError(
                path,
                f"an intervention of {', '.join(INTERVENTIONS)}",
                line=row + 2,
                column="intervention",
                found=kind,
            )
    for column in ("scene", "frame", "ego_id", "lane_offset"):
        values = pd.to_numeric(table[column], errors="coerce").to_numpy()
        bad = np.flatnonzero(~np.isfinite(values) | (values != np.round(values)))
        if bad.size:
            raise DataFormatError(
                path,
                f"an integer {column}",
                line=int(bad[0]) + 2,
                column=column,
                found=str(table[column].iloc[bad[0]]),
            )
        table[column] = values.astype(np.int64)
    for world in [FACTUAL_WORLD, *sorted(set(table["intervention"]))]:
        if not world_root(root, world).is_dir():
            raise DataFormatError(path, f"a world directory {world}/ beside it", found="none")
    return Manifest(Path(root), table[list(MANIFEST_COLUMNS)].reset_index(drop=True))
