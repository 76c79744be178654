import json
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from lightning.fabric.utilities.apply_func import move_data_to_device
from lightning.pytorch.utilities.data import _update_dataloader
from omegaconf import OmegaConf
from torch.utils.data import DistributedSampler

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.datamodule import (
    HighDDataModule,
    InMemoryDataModule,
    NGSIMDataModule,
    SmallSplitWarning,
    TrajectoryDataModule,
    bundled_root,
)
from epn_lightning.data.maneuvers import MANEUVER_NAMES
from epn_lightning.errors import ConfigValueError, EmptySplitError
from epn_lightning.prepare import CONFIG_DIR, prepare
from epn_lightning.testing import synthetic_recording

TH, TF = 15, 25
FLOAT_FIELDS = {
    "hist",
    "hist_speed",
    "hist_accel",
    "fut",
    "nbr_hist",
    "nbr_speed",
    "nbr_accel",
    "plan",
    "ego_hist",
    "ego_speed",
}


@pytest.fixture(scope="module")
def memory_dm(tmp_path_factory: pytest.TempPathFactory) -> InMemoryDataModule:
    rec = synthetic_recording(num_vehicles=80, duration_s=120.0, seed=5)
    dm = InMemoryDataModule([rec], cache_dir=str(tmp_path_factory.mktemp("cache")), batch_size=16)
    dm.prepare_data()
    dm.setup("fit")
    return dm


def check_batch(batch: TrajectoryBatch, rows: int, cols: int) -> None:
    b, n = batch.batch_size, batch.nbr_hist.shape[0]
    assert batch.hist.shape == (b, TH, 2) and batch.fut.shape == (b, TF, 2) and batch.plan.shape == (b, TF, 2)
    assert batch.hist_speed.shape == batch.hist_accel.shape == (b, TH)
    assert batch.nbr_hist.shape == (n, TH, 2) and batch.nbr_valid.shape == batch.nbr_speed.shape == (n, TH)
    for f in fields(batch):
        tensor = getattr(batch, f.name)
        expected = (
            torch.float32 if f.name in FLOAT_FIELDS else torch.bool if f.name == "nbr_valid" else torch.int64
        )
        assert tensor.dtype == expected, f.name
    assert torch.all(batch.hist[:, -1] == 0)
    assert batch.nbr_valid[:, -1].all()  # every neighbour is present at t
    assert torch.all(batch.nbr_hist[~batch.nbr_valid] == 0)
    assert int(batch.nbr_sample.max()) < b and torch.all(batch.nbr_sample[1:] >= batch.nbr_sample[:-1])
    assert torch.all((batch.nbr_cell >= 0) & (batch.nbr_cell < rows * cols))
    centre = (rows // 2) * cols + cols // 2
    assert not torch.any(batch.nbr_cell == centre) and not torch.any(batch.ego_cell == centre)
    assert torch.all(batch.lat_label <= 2) and torch.all(batch.lon_label <= 1)
    assert torch.all((batch.relation >= 0) & (batch.relation <= 3))
    assert batch.ego_hist.shape == (b, TH, 2) and batch.ego_speed.shape == (b,)
    assert torch.all(batch.target_id != batch.ego_id)


def test_batches_from_the_loaders(memory_dm: InMemoryDataModule) -> None:
    for loader in (memory_dm.train_dataloader(), memory_dm.val_dataloader(), memory_dm.test_dataloader()):
        batch = next(iter(loader))
        assert batch.batch_size == 16
        check_batch(batch, 25, 5)
    assert memory_dm.recording_names == ["synthetic"]
    assert set(memory_dm.summary["samples_per_maneuver"]) == set(MANEUVER_NAMES)


def test_getitems_equals_per_sample_gathering(memory_dm: InMemoryDataModule) -> None:
    ds = memory_dm.datasets["train"]
    indices = [5, 0, 17, 3, len(ds) - 1]
    batch = ds.__getitems__(indices)
    singles = [ds[i] for i in indices]
    for f in fields(TrajectoryBatch):
        expected = torch.cat([getattr(s, f.name) for s in singles])
        if f.name == "nbr_sample":
            expected = torch.cat([torch.full_like(s.nbr_sample, k) for k, s in enumerate(singles)])
        torch.testing.assert_close(getattr(batch, f.name), expected, msg=f.name)


def test_future_and_plan_are_rows_relative_to_the_target(memory_dm: InMemoryDataModule) -> None:
    ds, a = memory_dm.datasets["val"], memory_dm.arrays
    batch = ds[3]
    sample = ds.sample_ids[3]
    target, ego = int(a["smp_target"][sample]), int(a["smp_ego"][sample])
    origin = a["row_pos"][target]
    np.testing.assert_allclose(batch.fut[0].numpy(), a["row_pos"][target + 1 : target + 26] - origin)
    np.testing.assert_allclose(batch.plan[0].numpy(), a["row_pos"][ego + 1 : ego + 26] - origin)
    assert a["row_vehicle"][target + 25] == a["row_vehicle"][target]
    assert int(batch.frame[0]) == int(a["row_frame"][target])


def test_transfer_and_distributed_sampler(memory_dm: InMemoryDataModule) -> None:
    batch = memory_dm.datasets["train"][0]
    moved = move_data_to_device(batch, torch.device("cpu"))
    assert isinstance(moved, TrajectoryBatch)
    loader = memory_dm.train_dataloader()
    sampler = DistributedSampler(loader.dataset, num_replicas=2, rank=1, shuffle=True)
    distributed = _update_dataloader(loader, sampler)
    assert distributed.batch_size == 16 and distributed.sampler is sampler
    batches = list(distributed)
    assert sum(b.batch_size for b in batches) == len(sampler)


def test_limit_samples_is_a_fixed_subset(memory_dm: InMemoryDataModule) -> None:
    kwargs = {"cache_dir": str(memory_dm.cache_dir), "limit_samples": 10}
    a, b = (
        InMemoryDataModule(memory_dm.recordings, **kwargs),
        InMemoryDataModule(memory_dm.recordings, **kwargs),
    )
    a.setup("fit")
    b.setup("fit")
    assert all(len(a.datasets[s]) == 10 for s in ("train", "val", "test"))
    np.testing.assert_array_equal(a.datasets["train"].sample_ids, b.datasets["train"].sample_ids)


def test_prepare_writes_the_summary(memory_dm: InMemoryDataModule) -> None:
    summary = prepare(memory_dm, show_progress=False)
    written = json.loads((Path(memory_dm.cache_dir) / "prepare_summary.json").read_text())
    assert written["cache_hit"] is True and written["samples"] == summary["samples"]
    split = written["samples_per_split"]
    assert split["train"] + split["val"] + split["test"] == written["samples"]
    assert sum(written["samples_per_maneuver"].values()) == written["samples"]
    for key in ("recordings", "vehicles", "lane_changes", "seconds", "cache_file"):
        assert key in written


@pytest.mark.parametrize("dataset", ["highd", "ngsim"])
def test_data_configs_compose_with_every_setting(dataset: str, tmp_path: Path) -> None:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("prepare", overrides=[f"data={dataset}", f"paths.cache_dir={tmp_path}"])
    pre = OmegaConf.to_container(cfg.data.preprocess, resolve=True)
    assert PreprocessConfig.from_dict(pre) == PreprocessConfig()
    assert set(pre) == {f.name for f in fields(PreprocessConfig)}
    dm = instantiate(cfg.data)
    assert isinstance(dm, HighDDataModule if dataset == "highd" else NGSIMDataModule)
    assert dm.cache_dir == tmp_path and dm.root is None and dm.preprocess == PreprocessConfig()


def test_bad_settings_fail_at_construction(tmp_path: Path) -> None:
    with pytest.raises(ConfigValueError, match="data.preprocess.histroy_steps: expected a known"):
        InMemoryDataModule([], cache_dir=str(tmp_path), preprocess={"histroy_steps": 3})
    with pytest.raises(
        ConfigValueError,
        match="config data.preprocess.kinematics: expected 'raw' or 'smoothed', found 'fancy'",
    ):
        InMemoryDataModule([], cache_dir=str(tmp_path), preprocess={"kinematics": "fancy"})
    with pytest.raises(ConfigValueError, match="data.name: expected 'highd'.*found 'ngsim'"):
        HighDDataModule(cache_dir=str(tmp_path), name="ngsim")
    with pytest.raises(ConfigValueError) as err:
        InMemoryDataModule([], cache_dir=str(tmp_path), preprocess={"history_steps": 0, "grid": {"rows": 0}})
    assert err.value.key == "data.preprocess.history_steps"
    assert err.value.hint is not None and "data.preprocess.grid.rows" in err.value.hint


def has_bundled(dataset: str) -> bool:
    root = bundled_root(dataset)
    return root.is_dir() and any(p.is_file() for p in root.rglob("*"))


@pytest.mark.parametrize("module", [HighDDataModule, NGSIMDataModule])
def test_bundled_sample_batches(module: type[TrajectoryDataModule], tmp_path: Path) -> None:
    if not has_bundled(module.dataset_name):
        pytest.skip(f"no bundled {module.dataset_name} sample data yet")
    dm = module(cache_dir=str(tmp_path), batch_size=32, limit_samples=200)
    dm.prepare_data()
    dm.setup("fit")
    assert dm.recording_names and dm.summary["samples"] > 0
    check_batch(next(iter(dm.train_dataloader())), 25, 5)
    check_batch(next(iter(dm.test_dataloader())), 25, 5)


def test_sim_eval_config_makes_every_vehicle_a_test_vehicle(shared_cache_dir: Path) -> None:
    """data=highd_sim_eval reads data/sim/highd-eval under the root and puts every sample in the
    test split; pointed at the bundled recording, its test split holds all of that recording's
    samples (the bundled 7:1:2 split's three parts together)."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("eval", overrides=["data=highd_sim_eval", "paths.root_dir=/srv/epn", "ckpt_path=x"])
        prepare_cfg = compose("prepare", overrides=["data=highd_sim_eval", "paths.root_dir=/srv/epn"])
    assert prepare_cfg.data.root == "/srv/epn/data/sim/highd-eval"
    assert cfg.data.name == "highd" and cfg.data.root == "/srv/epn/data/sim/highd-eval"
    assert list(cfg.data.preprocess.split) == [0.0, 0.0, 1.0]
    bundled = HighDDataModule(cache_dir=str(shared_cache_dir))
    bundled.setup()
    sizes = {split: len(dataset) for split, dataset in bundled.datasets.items()}
    assert min(sizes.values()) > 0
    dm = instantiate(cfg.data, root=str(bundled_root("highd")), cache_dir=str(shared_cache_dir))
    dm.setup()
    assert {split: len(dataset) for split, dataset in dm.datasets.items()} == {
        "train": 0,
        "val": 0,
        "test": sum(sizes.values()),
    }


def test_training_on_a_split_without_train_share_fails_clearly(tmp_path: Path) -> None:
    rec = synthetic_recording(num_vehicles=20, duration_s=30.0, seed=5)
    dm = InMemoryDataModule([rec], cache_dir=str(tmp_path), preprocess={"split": [0.0, 0.0, 1.0]})
    dm.setup()
    assert len(dm.datasets["test"]) > 0
    assert len(next(iter(dm.test_dataloader())).fut) > 0
    with pytest.raises(
        EmptySplitError,
        match=r"expected training samples, found none: preprocess.split = \[0\.0, 0\.0, 1\.0\]",
    ) as err:
        dm.train_dataloader()
    assert err.value.hint is not None and "epn-eval" in err.value.hint
    assert dm.check_splits()["test"] > 0  # a split without a share is not required


def test_a_split_without_samples_is_refused_and_a_small_one_warned(tmp_path: Path) -> None:
    rec = synthetic_recording(num_vehicles=4, duration_s=40.0, seed=5, lanes=2, road_length_m=300.0)
    dm = InMemoryDataModule([rec], cache_dir=str(tmp_path))
    with pytest.raises(EmptySplitError) as err:
        dm.check_splits()
    counts = dm.build_cache()["samples_per_split"]
    assert counts["val"] == 0 and counts["train"] > 0
    assert "expected samples in the train, val, test splits, found none in val" in str(err.value)
    assert err.value.hint is not None and "leaves val without a target" in err.value.hint
    with pytest.warns(SmallSplitWarning, match=r"the test split has only \d+ samples"):
        assert dm.check_splits(["train", "test"]) == counts


def test_group_target_sampler_puts_a_target_rows_samples_in_one_batch(shared_cache_dir: Path) -> None:
    """data.sampler=group_target: the bundled highD sample's 19,583 training samples come from
    fewer target rows; grouped, a batch holds fewer distinct rows than a shuffled one."""
    distinct = {}
    for sampler in ("shuffle", "group_target"):
        dm = HighDDataModule(cache_dir=str(shared_cache_dir), batch_size=64, sampler=sampler)
        dm.setup()
        batch = next(iter(dm.train_dataloader()))
        keys = torch.stack([batch.recording, batch.target_id, batch.frame], dim=1)
        distinct[sampler] = torch.unique(keys, dim=0).shape[0]
    assert distinct["group_target"] < 50 < distinct["shuffle"]
    with pytest.raises(ValueError, match="data.sampler must be one of"):
        HighDDataModule(cache_dir=str(shared_cache_dir), sampler="grouped")
