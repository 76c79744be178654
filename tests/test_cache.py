import errno
import os
import pickle
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from epn_lightning import atomic
from epn_lightning.atomic import _temporary_sibling, atomic_write_bytes, atomic_write_text
from epn_lightning.data import cached_samples
from epn_lightning.data.cache import (
    CACHE_VERSION,
    ENTRY_DATASET,
    ENTRY_KEY,
    LOCK_FILE,
    CacheWarning,
    CorruptCacheError,
    cache_key,
    cache_lock,
    cache_path,
    entry_identity,
    load_arrays,
    save_arrays,
    summary_path,
)
from epn_lightning.data.config import GridConfig, PreprocessConfig
from epn_lightning.data.datamodule import InMemoryDataModule, NGSIMDataModule
from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.samples import verify_arrays
from epn_lightning.errors import as_user_error
from epn_lightning.prepare import prepare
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

    monkeypatch.setattr(cached_samples, "build_arrays", no_rebuild)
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
    def broken_save(path: Path, arrays, key: str, dataset: str) -> None:
        def write(handle) -> None:
            handle.write(b"half")
            raise OSError("no space left")

        atomic_write_bytes(path, write)

    monkeypatch.setattr(cached_samples, "save_entry", broken_save)
    with pytest.raises(OSError, match="no space"):
        scene_module(tmp_path / "cache").build_cache()
    cache = tmp_path / "cache"
    assert [p.name for p in cache.iterdir()] == [LOCK_FILE]  # the lock's file, no entry


def test_bad_raw_input_raises_before_writing(tmp_path: Path) -> None:
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "trajectories.txt").write_text(ngsim_line(1, 1) + "\n1 2 3\n")  # line 2: 3 columns instead of 18
    dm = NGSIMDataModule(root=str(raw), cache_dir=str(tmp_path / "cache"))
    with pytest.raises(DataFormatError, match="trajectories.txt, line 2"):
        dm.prepare_data()
    cache = tmp_path / "cache"
    assert not cache.exists() or [p.name for p in cache.iterdir()] == [LOCK_FILE]  # no entry


def test_the_sample_format_is_part_of_the_cache_file_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A change of what a sample holds (SAMPLE_FORMAT) gives another cache file."""
    dm = NGSIMDataModule(cache_dir=str(tmp_path))
    before = dm.cache_file()
    monkeypatch.setattr(cached_samples, "SAMPLE_FORMAT", "samples-changed")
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


def other_scene_module(cache_dir: Path) -> InMemoryDataModule:
    rec = scene_recording(
        [(1, 2, 0.0, 0.0), (2, 2, 0.0, 30.0), (3, 3, 3.6, 10.0), (4, 1, -3.6, 40.0)], 1, 120
    )
    return InMemoryDataModule([rec], cache_dir=str(cache_dir))


def test_an_entry_copied_over_another_keys_name_is_rebuilt(tmp_path: Path) -> None:
    """The issue's reproduction: one entry's file (and summary) under another entry's name was a
    cache hit on the wrong samples; the key inside the file tells them apart."""
    first, second = scene_module(tmp_path).build_cache(), other_scene_module(tmp_path).build_cache()
    entry, impostor = Path(second["cache_file"]), Path(first["cache_file"])
    assert first["samples"] != second["samples"]
    entry.write_bytes(impostor.read_bytes())
    entry.with_suffix(".json").write_bytes(impostor.with_suffix(".json").read_bytes())
    expected = f"{entry}: corrupt cache entry .*holds the entry of {impostor.stem}, not of {entry.stem}"
    with pytest.warns(CacheWarning, match=expected):
        again = other_scene_module(tmp_path).build_cache()
    assert again["cache_hit"] is False and again["samples"] == second["samples"]
    dm = other_scene_module(tmp_path)
    dm.setup()
    assert dm.summary["samples"] == second["samples"] == sum(len(d) for d in dm.datasets.values())


def test_an_entry_without_its_key_or_of_another_dataset_is_refused(tmp_path: Path) -> None:
    dm = scene_module(tmp_path)
    entry = Path(dm.build_cache()["cache_file"])
    arrays = load_arrays(entry)
    key = dm.cache_entry_key()
    entry_identity(entry, dict(arrays), key, "memory")  # its own: accepted
    with pytest.raises(CorruptCacheError, match=f"holds the entry of ngsim-{key[:16]}, not of memory-"):
        entry_identity(entry, {**arrays, ENTRY_DATASET: np.array("ngsim")}, key, "memory")
    save_arrays(entry, {k: v for k, v in arrays.items() if k not in (ENTRY_KEY, ENTRY_DATASET)})
    with pytest.warns(CacheWarning, match="no cache key and dataset inside the entry"):
        assert scene_module(tmp_path).build_cache()["cache_hit"] is False


def test_a_crashed_writers_temporary_files_are_removed_under_the_lock(tmp_path: Path) -> None:
    dm = scene_module(tmp_path)
    dm.build_cache()
    stale = [_temporary_sibling(dm.cache_file()), _temporary_sibling(tmp_path / "prepare_summary.json")]
    (tmp_path / "notes.tmp").write_text("not ours")
    assert scene_module(tmp_path).build_cache()["cache_hit"] is True
    assert not any(p.exists() for p in stale) and (tmp_path / "notes.tmp").exists()


@pytest.fixture
def read_only(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[[Path], None]]:
    """Make a directory read-only (chmod; as root, which chmod does not stop, its writes fail as
    they would)."""
    made: list[Path] = []
    real = atomic._temporary_sibling

    def unwritable(target: Path) -> Path:
        if target.parent in made:
            raise PermissionError(errno.EACCES, "Permission denied", str(target.with_name("." + target.name)))
        return real(target)

    def make(directory: Path) -> None:
        directory.chmod(0o555)
        made.append(directory)
        if os.geteuid() == 0:
            monkeypatch.setattr(atomic, "_temporary_sibling", unwritable)

    yield make
    for directory in made:
        directory.chmod(0o755)


def test_a_read_only_cache_is_read_and_prepare_only_warns(tmp_path: Path, read_only) -> None:
    cache = tmp_path / "cache"
    rec = synthetic_recording(num_vehicles=60, duration_s=60.0, seed=1)

    def module() -> InMemoryDataModule:
        return InMemoryDataModule([rec], cache_dir=str(cache))

    built = prepare(module(), show_progress=False)
    assert built["cache_hit"] is False
    assert built["summary_file"] == str(summary_path(Path(built["cache_file"])))
    read_only(cache)
    with pytest.warns(CacheWarning, match=r"prepare_summary.json: not written \(permission denied\)"):
        summary = prepare(module(), show_progress=False)
    assert summary["cache_hit"] is True and summary["summary_file"] is None
    assert summary["samples"] == built["samples"]
    dm = module()
    dm.setup()
    assert sum(len(d) for d in dm.datasets.values()) == built["samples"]
    with pytest.raises(OSError) as unwritable:  # a write that must happen names the target
        atomic_write_text(cache / "other.json", "{}")
    message = str(as_user_error(unwritable.value))
    expected = "expected a location this process can write, found permission denied"
    assert message == f"{cache / 'other.json'}: {expected}" and ".tmp" not in message


HOLDER = """
import sys, time
from filelock import FileLock
lock = FileLock(sys.argv[1])
lock.acquire()
print("held", flush=True)
time.sleep(1.0)
lock.release()
"""


def test_the_cache_lock_is_a_lock_file_other_processes_wait_on(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    cache.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(cache / LOCK_FILE)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        started = time.monotonic()
        with cache_lock(cache):
            waited = time.monotonic() - started
    finally:
        holder.wait(timeout=30)
    assert waited > 0.7 and (cache / LOCK_FILE).is_file()


READER = """
import os, sys
from pathlib import Path
from epn_lightning.data.cache import LOCK_FILE, cache_lock, load_arrays
cache = Path(sys.argv[1])
with cache_lock(cache):
    arrays = load_arrays(cache / "entry.npz")
print(sorted(arrays), (cache / LOCK_FILE).exists())
"""


def test_a_cache_where_no_lock_file_can_be_made_is_read_without_a_lock(tmp_path: Path) -> None:
    """A read-only cache directory without a lock file yet (another user's) is read. As root,
    whom chmod does not stop, the reader runs without the capability that overrides it."""
    cache = tmp_path / "cache"
    cache.mkdir()
    save_arrays(cache / "entry.npz", {"a": np.arange(3)})
    command = [sys.executable, "-c", READER, str(cache)]
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("root without setpriv: no directory is read-only to this process")
        command = [
            setpriv,
            "--inh-caps=-all",
            "--bounding-set=-dac_override,-dac_read_search",
            "--",
            *command,
        ]
    cache.chmod(0o555)
    try:
        result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    finally:
        cache.chmod(0o755)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.split() == ["['a']", "False"]
