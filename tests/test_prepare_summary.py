"""epn-prepare's summaries: one beside each cache entry, and `prepare_summary.json` pointing at
the latest prepare's entry (a build or a hit)."""

import json
from pathlib import Path
from typing import Any

from epn_lightning.data.cache import LATEST_SUMMARY, summary_path
from epn_lightning.data.datamodule import InMemoryDataModule
from epn_lightning.prepare import prepare
from epn_lightning.testing import synthetic_recording

RECORDING = synthetic_recording(num_vehicles=60, duration_s=60.0, seed=1)


def prepared(cache: Path, history_steps: int) -> dict[str, Any]:
    """epn-prepare's summary of the recording with these history steps, cached in `cache`."""
    settings = {"history_steps": history_steps}
    module = InMemoryDataModule([RECORDING], cache_dir=str(cache), preprocess=settings)
    return prepare(module, show_progress=False)


def read(path: Path | str) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


def test_each_entry_keeps_its_summary_and_the_pointer_names_the_latest(tmp_path: Path) -> None:
    first, second = prepared(tmp_path, 15), prepared(tmp_path, 5)
    assert first["cache_file"] != second["cache_file"] and first["samples"] != second["samples"]
    for summary in (first, second):
        own = summary_path(Path(summary["cache_file"]))
        assert summary["summary_file"] == str(own) and own.parent == tmp_path
        saved = read(own)
        assert saved["samples"] == summary["samples"] and saved["cache_key"] == summary["cache_key"]
        assert saved["samples_per_split"] == summary["samples_per_split"]
    latest = read(tmp_path / LATEST_SUMMARY)
    assert latest["summary_file"] == second["summary_file"] and latest["samples"] == second["samples"]
    assert latest["cache_hit"] is False

    hit = prepared(tmp_path, 15)
    assert hit["cache_hit"] is True and hit["summary_file"] == first["summary_file"]
    latest = read(tmp_path / LATEST_SUMMARY)
    assert latest["cache_hit"] is True and latest["summary_file"] == first["summary_file"]
    assert latest["samples"] == first["samples"] and latest["cache_file"] == first["cache_file"]
    assert read(first["summary_file"]) == read(summary_path(Path(first["cache_file"])))  # kept as built


def test_a_hit_on_an_entry_without_its_summary_writes_it(tmp_path: Path) -> None:
    built = prepared(tmp_path, 15)
    own = Path(built["summary_file"])
    own.unlink()
    hit = prepared(tmp_path, 15)
    saved = read(own)
    assert hit["cache_hit"] is True and hit["summary_file"] == str(own)
    assert saved["cache_key"] == built["cache_key"] and saved["samples"] == built["samples"]
    assert "cache_hit" not in saved and "seconds" not in saved
    again = prepared(tmp_path, 15)
    assert {key: again[key] for key in saved} == saved  # read back as the entry's own summary
