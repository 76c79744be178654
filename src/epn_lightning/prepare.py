"""`epn-prepare data=highd|ngsim [data.root=DIR]`: build (or find) the preprocessed sample cache.

Prints a summary and writes `prepare_summary.json` into the cache directory: recordings,
vehicles, samples per split, lane changes, samples per manoeuvre class, seconds, cache file,
and whether the cache was already there. A populated cache directory that cannot be written is
read: the summary is then printed only, with a warning. The data stack (torch, Lightning) is
imported when the datamodule is built, so `--help` answers without it.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import hydra
from omegaconf import DictConfig

from epn_lightning.atomic import WriteError
from epn_lightning.errors import reports_user_errors
from epn_lightning.hydra_app import CONFIG_DIR, instantiate_config
from epn_lightning.schemas import validate_config

if TYPE_CHECKING:
    from epn_lightning.data.datamodule import TrajectoryDataModule
    from epn_lightning.data.schema import Recording

__all__ = ["CONFIG_DIR", "main", "prepare"]


def prepare(datamodule: TrajectoryDataModule, show_progress: bool = True) -> dict[str, Any]:
    """Build the datamodule's cache with a progress bar over recordings; write the summary;
    refuse (EmptySplitError) a split with a share but no sample."""
    from tqdm import tqdm

    from epn_lightning.data.cache import CacheWarning, cache_lock, save_summary

    def progress(recordings: Iterable[Recording]) -> Iterable[Recording]:
        return tqdm(list(recordings), desc="recordings", unit="rec", disable=not show_progress)

    summary = datamodule.build_cache(progress)
    summary_path = Path(datamodule.cache_dir) / "prepare_summary.json"
    try:
        with cache_lock(datamodule.cache_dir):  # every write into the cache directory holds its lock
            save_summary(summary_path, summary)
        summary["summary_file"] = str(summary_path)
    except WriteError as error:
        reason = (error.strerror or type(error).__name__).lower()
        warnings.warn(
            f"{summary_path}: not written ({reason}); the cache was read, the summary is printed only",
            CacheWarning,
            stacklevel=2,
        )
        summary["summary_file"] = None
    datamodule.check_splits()  # after the summary is written: it shows what was found
    return summary


@hydra.main(config_path=CONFIG_DIR, config_name="prepare", version_base="1.3")
@reports_user_errors("epn-prepare")
def main(cfg: DictConfig) -> None:
    validate_config(cfg)
    datamodule = instantiate_config(cfg.data, "data")
    summary = prepare(datamodule)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
