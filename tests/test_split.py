"""Splits: by target vehicle (the paper's) and the leak-free time blocks, and the leak measured."""

from pathlib import Path

import numpy as np
import pytest

from epn_lightning.data.datamodule import InMemoryDataModule
from epn_lightning.data.dataset import expand_csr
from epn_lightning.data.split import TEST, TRAIN, VAL, time_split
from epn_lightning.errors import ConfigValueError
from epn_lightning.testing import synthetic_recording


def test_time_split_blocks_are_contiguous_and_windows_of_two_splits_far_apart() -> None:
    frame = np.arange(0, 2001)  # (2001,) one sample per raw frame of a 0..2000 recording
    before, after = 20, 30
    split = time_split(frame, 0, 2000, (0.7, 0.1, 0.2), before, after)
    kept = split >= 0
    assert list(np.unique(split[kept])) == [TRAIN, VAL, TEST]
    assert np.all(np.diff(split[kept]) >= 0)  # train, then val, then test: contiguous blocks
    start, end = frame - before, frame + after
    for earlier, later in ((TRAIN, VAL), (VAL, TEST), (TRAIN, TEST)):
        gap = start[split == later].min() - end[split == earlier].max()
        assert gap >= before + after, (earlier, later, gap)
    assert split[0] == TRAIN and split[-1] == TEST  # nothing is kept clear at the ends
    assert (split == -1).sum() == pytest.approx(2 * 2 * (before + after), abs=4)


def test_time_split_without_a_share_needs_no_gap_at_that_end() -> None:
    frame = np.arange(0, 501)
    assert np.all(time_split(frame, 0, 500, (0.0, 0.0, 1.0), 10, 20) == TEST)
    split = time_split(frame, 0, 500, (0.8, 0.2, 0.0), 10, 20)
    assert set(np.unique(split)) == {-1, TRAIN, VAL} and split[-1] == VAL
    with pytest.raises(ConfigValueError, match="data.preprocess.split"):
        time_split(frame, 0, 500, (0.5, -0.5, 1.0), 10, 20)


def vehicles_seen_in(arrays: dict[str, np.ndarray], split: int) -> set[int]:
    """Vehicle ids a split's samples hold as target, ego or grid neighbour."""
    samples = arrays["smp_split"] == split
    target, ego = arrays["smp_target"][samples], arrays["smp_ego"][samples]
    _, entry = expand_csr(arrays["nbr_ptr"], target.astype(np.int64))
    rows = np.concatenate([target, ego, arrays["nbr_row"][entry]])
    return {int(v) for v in np.unique(arrays["row_vehicle"][rows])}


@pytest.mark.parametrize("split_by", ["vehicle", "time"])
def test_leakage_is_measured_and_time_split_has_none(tmp_path: Path, split_by: str) -> None:
    rec = synthetic_recording(num_vehicles=300, duration_s=600.0, seed=2, road_length_m=400.0)
    dm = InMemoryDataModule([rec], cache_dir=str(tmp_path), preprocess={"split_by": split_by})
    summary = dm.build_cache()
    dm.setup()
    assert dm.arrays is not None
    leakage = summary["leakage"]
    assert summary["split_by"] == split_by and min(summary["samples_per_split"].values()) > 0
    test_vehicles = {
        int(v) for v in dm.arrays["row_vehicle"][dm.arrays["smp_target"][dm.arrays["smp_split"] == TEST]]
    }
    seen_in_training = vehicles_seen_in(dm.arrays, TRAIN) & test_vehicles
    if split_by == "vehicle":
        assert leakage["test_target_rows_as_train_ego"] > 0
        assert leakage["train_neighbour_entries_of_test_vehicles"] > 0 and seen_in_training
    else:
        assert leakage["test_target_rows_as_train_ego"] == 0
        assert leakage["train_neighbour_entries_of_test_vehicles"] == 0 and not seen_in_training
    assert 0 < leakage["test_target_rows"] and leakage["train_neighbour_entries"] > 0
