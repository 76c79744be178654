"""`epn-prepare data=highd|ngsim [data.root=DIR]`: build (or find) the preprocessed sample cache.

Prints a summary: recordings, vehicles, samples per split, lane changes, samples per manoeuvre
class, seconds, cache file, and whether the cache was already there. Each cache entry has its own
summary beside it (`<dataset>-<key>.json` next to `<dataset>-<key>.npz`, written when the entry is
built); `prepare_summary.json` in the cache directory is a copy of the latest prepare's summary,
hit or build, whose `summary_file` names that entry's own one. A populated cache directory that
cannot be written is read: the summary is then printed only, with a warning. The data stack
(torch, Lightning) is imported when the datamodule is built, so `--help` answers without it.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import hydra
from omegaconf import DictConfig

from epn_lightning.atomic import WriteError
from epn_lightning.errors import reports_user_errors
from epn_lightning.hydra_app import CONFIG_DIR, fast_help, instantiate_config
from epn_lightning.quiet import setup_console
from epn_lightning.schemas import validate_config

if TYPE_CHECKING:
    from epn_lightning.data.datamodule import TrajectoryDataModule
    from epn_lightning.data.schema import Recording

__all__ = ["CONFIG_DIR", "main", "prepare"]


def prepare(datamodule: TrajectoryDataModule, show_progress: bool = True) -> dict[str, Any]:
    """Build the datamodule's cache, with progress bars over the raw files read (bytes, with the
    rows they held) and over the rows turned into samples; write the summary; refuse
    (EmptySplitError) a split with a share but no sample."""
    from tqdm import tqdm

    from epn_lightning.data.rawio import reporting_files

    files = [] if datamodule.cache_file().exists() else datamodule.input_files()
    reading = tqdm(
        total=sum(path.stat().st_size for path in files),
        desc="reading",
        unit="B",
        unit_scale=True,
        unit_divisor=1024,
        disable=not show_progress or not files,
    )
    rows_read = 0

    def file_done(paths: Sequence[Path], rows: int) -> None:
        nonlocal rows_read
        rows_read += rows
        reading.set_postfix_str(f"{rows_read:,} rows", refresh=False)
        reading.update(sum(path.stat().st_size for path in paths))

    def progress(recordings: Iterable[Recording]) -> Iterator[Recording]:
        reading.close()
        items = list(recordings)
        total = sum(len(recording.tracks) for recording in items)
        with tqdm(
            total=total, desc="samples", unit="rows", unit_scale=True, disable=not show_progress
        ) as bar:
            for recording in items:
                yield recording
                bar.update(len(recording.tracks))

    try:
        with reporting_files(file_done):
            summary = datamodule.build_cache(progress)
    finally:
        reading.close()
    summary["summary_file"] = save_summaries(datamodule, summary)
    datamodule.check_splits()  # after the summary is written: it shows what was found
    return summary


def save_summaries(datamodule: TrajectoryDataModule, summary: dict[str, Any]) -> str | None:
    """Under the cache lock: give the entry its own summary where it has none (one removed: the
    datamodule's summary of the entry then has no `cache_key`, which this adds), and point the
    cache directory's LATEST_SUMMARY at it. Returns the entry's summary file; None, with a
    CacheWarning, where the cache cannot be written (it was read)."""
    from epn_lightning.data.cache import (
        LATEST_SUMMARY,
        CacheWarning,
        cache_lock,
        save_latest_summary,
        save_summary,
        summary_path,
    )

    cache_dir = Path(datamodule.cache_dir)
    try:
        with cache_lock(cache_dir):
            if "cache_key" not in summary:
                summary.update(cache_key=datamodule.cache_entry_key(), dataset=datamodule.dataset_name)
                summary.setdefault("root", str(datamodule.data_root))
                own = {k: v for k, v in summary.items() if k not in ("cache_hit", "seconds")}
                save_summary(summary_path(Path(summary["cache_file"])), own)
            return str(save_latest_summary(cache_dir, summary))
    except WriteError as error:
        reason = (error.strerror or type(error).__name__).lower()
        target = Path(error.filename) if error.filename else cache_dir / LATEST_SUMMARY
        warnings.warn(
            f"{target}: not written ({reason}); the cache was read, the summary is printed only",
            CacheWarning,
            stacklevel=3,
        )
        return None


@fast_help
@hydra.main(config_path=CONFIG_DIR, config_name="prepare", version_base="1.3")
@reports_user_errors("epn-prepare")
def main(cfg: DictConfig) -> None:
    setup_console("epn-prepare")
    validate_config(cfg)
    datamodule = instantiate_config(cfg.data, "data")
    summary = prepare(datamodule)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
