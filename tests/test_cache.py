import os
import pickle
import threading
from pathlib import Path

import numpy as np
import pytest

from epn_lightning.atomic import atomic_write_bytes
from epn_lightning.data import datamodule as datamodule_module
from epn_lightning.data.cache import (
    CACHE_VERSION,
    CacheWarning,
    CorruptCacheError,
    cache_key,
    cache_path,
    load_arrays,
    save_arrays,
)
from epn_lightning.data.config import GridConfig, PreprocessConfig
from epn_lightning.data.datamodule import InMemoryDataModule, NGSIMDataModule
from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.samples import verify_arrays
from epn_lightning.testing import scene_recording, synthetic_recording
from tests.test_bad_input import ngsim_line


def raw_file(tmp_path: Path, name: str = "a.txt", text: str = "1 2 3\n") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_key_depends_on_files_settings_and_dataset(tmp_path: Path) -> None:
    path = raw_file(tmp_path)
    key = cache_key([path], PreprocessConfig(), "ngsim")
    assert len(key) == 64 and key == cache_key([path], PreprocessConfig(), "ngsim")
    assert key != cache_key([path], PreprocessConfig(history_steps=10), "ngsim")
    assert key != cache_key([path], PreprocessConfig(grid=GridConfig(rows=13)), "ngsim")
    assert key != cache_key([path], PreprocessConfig(), "highd")
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    assert key == cache_key([path], PreprocessConfig(), "ngsim")  # touching a file changes nothing
    path.write_text("1 2 4\n")  # same size, and the old mtime restored: the content decides
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert key != cache_key([path], PreprocessConfig(), "ngsim")
    assert CACHE_VERSION >= 2


def test_cache_path_name(tmp_path: Path) -> None:
    assert cache_path(tmp_path, "highd", "ab" * 32) == tmp_path / f"highd-{'ab' * 8}.npz"


def test_arrays_round_trip(tmp_path: Path) -> None:
    arrays = {
        "a": np.arange(6, dtype=np.int16).reshape(3, 2),
        "names": np.array(["x", "yz"]),
        "s": np.array("{}"),
    }
    path = tmp_path / "sub" / "c.npz"
    save_arrays(path, arrays)
    loaded = load_arrays(path)
    assert sorted(loaded) == ["a", "names", "s"]
    np.testing.assert_array_equal(loaded["a"], arrays["a"])
    assert loaded["a"].dtype == np.int16
    assert loaded["names"].tolist() == ["x", "yz"] and str(loaded["s"]) == "{}"
    assert [p.name for p in path.parent.iterdir()] == ["c.npz"]


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    def fail(handle) -> None:
        handle.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write_bytes(tmp_path / "c.npz", fail)
    assert list(tmp_path.iterdir()) == []


def scene_module(cache_dir: Path, **kwargs) -> InMemoryDataModule:
    rec = scene_recording([(1, 2, 0.0, 0.0), (2, 2, 0.0, 20.0), (3, 1, -3.6, 5.0)], 1, 120)
    return InMemoryDataModule([rec], cache_dir=str(cache_dir), **kwargs)


def test_second_build_is_a_cache_hit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    first = scene_module(tmp_path).build_cache()
    assert first["cache_hit"] is False and Path(first["cache_file"]).exists()

    def no_rebuild(*args, **kwargs):
        raise AssertionError("a cache hit must not rebuild")

    monkeypatch.setattr(datamodule_module, "build_arrays", no_rebuild)
    second = scene_module(tmp_path).build_cache()
    assert second["cache_hit"] is True and second["cache_file"] == first["cache_file"]
    assert second["samples"] == first["samples"] > 0
    dm = scene_module(tmp_path)
    dm.setup("fit")
    assert dm.summary["samples"] == first["samples"]


def test_changed_setting_is_a_miss(tmp_path: Path) -> None:
    first = scene_module(tmp_path).build_cache()
    other = scene_module(tmp_path, preprocess={"history_steps": 10}).build_cache()
    assert other["cache_hit"] is False and other["cache_file"] != first["cache_file"]
    assert other["samples"] > first["samples"]  # a shorter history admits more target rows


def test_failing_build_leaves_no_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken_save(path: Path, arrays) -> None:
        def write(handle) -> None:
            handle.write(b"half")
            raise OSError("no space left")

        atomic_write_bytes(path, write)

    monkeypatch.setattr(datamodule_module, "save_arrays", broken_save)
    with pytest.raises(OSError, match="no space"):
        scene_module(tmp_path / "cache").build_cache()
    cache = tmp_path / "cache"
    assert not cache.exists() or list(cache.iterdir()) == []


def test_bad_raw_input_raises_before_writing(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "trajectories.txt").write_text(ngsim_line(1, 1) + "\n1 2 3\n")  # line 2: 3 columns instead of 18
    dm = NGSIMDataModule(root=str(raw), cache_dir=str(tmp_path / "cache"))
    with pytest.raises(DataFormatError, match="trajectories.txt, line 2"):
        dm.prepare_data()
    assert not (tmp_path / "cache").exists() or list((tmp_path / "cache").iterdir()) == []


def test_the_sample_format_is_part_of_the_cache_file_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A change of what a sample holds (SAMPLE_FORMAT) gives another cache file."""
    dm = NGSIMDataModule(cache_dir=str(tmp_path))
    before = dm.cache_file()
    monkeypatch.setattr(datamodule_module, "SAMPLE_FORMAT", "samples-changed")
    assert NGSIMDataModule(cache_dir=str(tmp_path)).cache_file() != before


def test_identical_files_under_two_names_are_refused(tmp_path: Path) -> None:
    first = raw_file(tmp_path, "a.txt", ngsim_line(1, 1) + "\n")
    copy = raw_file(tmp_path, "b.txt", ngsim_line(1, 1) + "\n")
    with pytest.raises(DataFormatError) as err:
        cache_key([copy, first], PreprocessConfig(), "ngsim")
    assert (
        str(err.value)
        == f"{copy}: expected raw files with distinct content, found 'the same content as {first}'"
    )


def test_corrupt_entry_is_rebuilt_with_a_warning(tmp_path: Path) -> None:
    first = scene_module(tmp_path).build_cache()
    entry = Path(first["cache_file"])
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])  # a truncated npz
    with pytest.warns(CacheWarning, match=f"{entry}: corrupt cache entry .*unreadable.*rebuilding it"):
        again = scene_module(tmp_path).build_cache()
    assert again["cache_hit"] is False and again["samples"] == first["samples"]
    verify_arrays(load_arrays(entry))
    arrays = load_arrays(entry)
    arrays["smp_ego"] = arrays["smp_ego"][:-1]  # a readable entry with inconsistent arrays
    save_arrays(entry, arrays)
    dm = scene_module(tmp_path)
    with pytest.warns(CacheWarning, match="smp_ego has .* entries, expected"):
        dm.setup("fit")
    assert sum(len(d) for d in dm.datasets.values()) == first["samples"]


def test_verify_arrays_catches_bad_indices_and_non_finite_values(tmp_path: Path) -> None:
    scene_module(tmp_path).build_cache()
    (entry,) = tmp_path.glob("*.npz")
    good = load_arrays(entry)
    verify_arrays(good)
    outside = {**good, "smp_ego": good["smp_ego"] + good["row_frame"].shape[0]}
    with pytest.raises(CorruptCacheError, match="smp_ego indexes outside"):
        verify_arrays(outside)
    speed = good["row_speed"].copy()
    speed[3] = np.inf
    with pytest.raises(CorruptCacheError, match="row_speed holds non-finite values"):
        verify_arrays({**good, "row_speed": speed})


def test_concurrent_prepares_build_once(tmp_path: Path) -> None:
    """Two datamodules prepare the same cache at once: one builds, the other waits on the lock
    and then hits (without the lock both would see no entry and both build)."""
    rec = synthetic_recording(num_vehicles=120, duration_s=60.0, seed=3)
    barrier = threading.Barrier(2)
    results: list[dict] = []

    def run() -> None:
        dm = InMemoryDataModule([rec], cache_dir=str(tmp_path))
        dm.cache_file()
        barrier.wait()
        results.append(dm.build_cache())

    threads = [threading.Thread(target=run) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert sorted(r["cache_hit"] for r in results) == [False, True]
    assert results[0]["samples"] == results[1]["samples"] > 0


def test_a_prepared_datamodule_pickles_without_its_arrays(tmp_path: Path) -> None:
    """epn-train checks the splits before fit; ddp_spawn then pickles the datamodule into every
    worker, which must not carry the sample arrays along."""
    dm = InMemoryDataModule(
        [synthetic_recording(num_vehicles=60, duration_s=60.0, seed=1)], cache_dir=str(tmp_path)
    )
    unbuilt = len(pickle.dumps(dm))
    dm.check_splits([])
    entry = Path(dm.build_cache()["cache_file"])
    assert len(pickle.dumps(dm)) - unbuilt < 10_000 < entry.stat().st_size
    dm.setup()
    assert dm.arrays is not None and len(dm.datasets["train"]) > 0
