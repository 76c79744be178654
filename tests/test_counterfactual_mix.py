"""Counterfactual augmentation (`data.counterfactual_mix`): the bundled counterfactual root's scenes,
in every world, join the training split of the bundled highD sample."""

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import torch

from epn_lightning.checkpoints import CheckpointMismatchError, check_resume_data, data_identity
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.counterfactual import FACTUAL_WORLD, read_manifest
from epn_lightning.data.counterfactual_mix import MixedSamples, check_mix_roots, counterfactual_parts
from epn_lightning.data.datamodule import HighDDataModule, bundled_root
from epn_lightning.data.sampler import GroupedShuffleSampler
from epn_lightning.errors import ConfigValueError, format_error
from epn_lightning.models.encoder import distinct_target_rows
from tests.run_helpers import FAST, run_train
from tests.test_cli_errors import assert_refused, run_script

ROOT = bundled_root("highd-counterfactual")
LIMIT = 1500


def assert_same_batch(a: TrajectoryBatch, b: TrajectoryBatch) -> None:
    for f in fields(TrajectoryBatch):
        assert torch.equal(getattr(a, f.name), getattr(b, f.name)), f.name


@pytest.fixture(scope="module")
def mixed(shared_cache_dir: Path) -> HighDDataModule:
    module = HighDDataModule(
        cache_dir=str(shared_cache_dir),
        limit_samples=LIMIT,
        counterfactual_mix=[str(ROOT)],
        counterfactual_repeat=3,
    )
    module.setup("fit")
    return module


@pytest.fixture(scope="module")
def plain(shared_cache_dir: Path) -> HighDDataModule:
    module = HighDDataModule(cache_dir=str(shared_cache_dir), limit_samples=LIMIT)
    module.setup("fit")
    return module


def test_concat_puts_batches_one_after_another_with_their_neighbours(plain: HighDDataModule) -> None:
    dataset = plain.datasets["train"]
    first, second = dataset.__getitems__([0, 1, 2]), dataset.__getitems__([7, 8])
    joined = TrajectoryBatch.concat([first, second])
    assert joined.batch_size == 5
    assert joined.nbr_sample.shape[0] == first.nbr_sample.shape[0] + second.nbr_sample.shape[0]
    assert_same_batch(joined.select(torch.tensor([0, 1, 2])), first)
    assert_same_batch(joined.select(torch.tensor([3, 4])), second)


def test_the_parts_are_the_manifest_scenes_of_every_world(mixed: HighDDataModule) -> None:
    manifest = read_manifest(ROOT)
    worlds = [FACTUAL_WORLD, *manifest.interventions]
    assert len(mixed.datasets["train"].parts) == 1 + len(worlds)
    parts = dict(zip(worlds, mixed.datasets["train"].parts[1:], strict=True))
    for world, dataset in parts.items():
        assert len(dataset) > 0, world
        batch = dataset.__getitems__(list(range(len(dataset))))
        scenes = manifest.table if world == FACTUAL_WORLD else manifest.scenes(world)
        wanted = set(zip(scenes["frame"], scenes["ego_id"], strict=True))
        found = set(zip(batch.frame.tolist(), batch.ego_id.tolist(), strict=True))
        assert found <= wanted, world
    # the same target under brake: the same history, the ego's plan ends shorter than in F/
    factual = parts[FACTUAL_WORLD].__getitems__(list(range(len(parts[FACTUAL_WORLD]))))
    braked = parts["brake"].__getitems__(list(range(len(parts["brake"]))))
    key = lambda b: list(zip(b.frame.tolist(), b.ego_id.tolist(), b.target_id.tolist(), strict=True))  # noqa: E731
    where = {k: i for i, k in enumerate(key(factual))}
    pairs = [(where[k], i) for i, k in enumerate(key(braked)) if k in where]
    assert pairs
    f_index, b_index = (torch.tensor(list(column)) for column in zip(*pairs, strict=True))
    assert torch.equal(factual.hist[f_index], braked.hist[b_index])
    assert bool((braked.plan[b_index, -1, 1] < factual.plan[f_index, -1, 1] - 1.0).all())


def test_the_training_split_is_the_split_and_the_scenes_repeated(
    mixed: HighDDataModule, plain: HighDDataModule
) -> None:
    train = mixed.datasets["train"]
    assert isinstance(train, MixedSamples)
    scene_samples = sum(len(p) for p in train.parts[1:])
    assert len(train) == len(plain.datasets["train"]) + 3 * scene_samples
    assert mixed.summary["counterfactual_mix"]["train_samples_per_epoch"] == len(train)
    for split in ("val", "test"):
        assert np.array_equal(mixed.datasets[split].sample_ids, plain.datasets[split].sample_ids)
    # index -> (part, sample): the split first, then each part's samples three times over
    n0, n1 = len(train.parts[0]), len(train.parts[1])
    part, position = train.locate(np.array([0, n0 - 1, n0, n0 + n1, n0 + 3 * n1 - 1]))
    assert part.tolist() == [0, 0, 1, 1, 1] and position.tolist() == [0, n0 - 1, 0, 0, n1 - 1]
    with pytest.raises(IndexError):
        train.locate(np.array([len(train)]))
    assert_same_batch(train.__getitems__([5]), plain.datasets["train"].__getitems__([5]))


def test_a_mixed_batch_keeps_each_worlds_rows_apart(mixed: HighDDataModule) -> None:
    train = mixed.datasets["train"]
    n0, n1 = len(train.parts[0]), len(train.parts[1])
    factual, braked = train.parts[1], train.parts[2]
    batch = train.__getitems__([0, n0, n0 + 3 * n1])  # split, F/, brake/ (all at recording index 0)
    assert batch.recording.tolist() == [
        0,
        len(train.parts[0].arrays["recording_names"]),
        0 + sum(len(p.arrays["recording_names"]) for p in (train.parts[0], factual)),
    ]
    assert batch.recording.unique().numel() == 3
    assert braked.arrays["recording_names"][0] == factual.arrays["recording_names"][0]
    every = train.__getitems__(list(range(n0 - 40, len(train), 7)))
    first, row = distinct_target_rows(every)  # histories differ only between distinct rows
    assert first.numel() <= every.batch_size and row.shape == (every.batch_size,)


def test_groups_keep_a_target_together_but_not_its_copies(mixed: HighDDataModule) -> None:
    train = mixed.datasets["train"]
    groups = train.groups()
    assert groups.shape == (len(train),)
    n0, n1 = len(train.parts[0]), len(train.parts[1])
    copies = groups[n0 : n0 + 3 * n1].reshape(3, n1)  # the F/ part's three copies
    assert len(set(copies[0]) & set(copies[1])) == 0
    assert np.array_equal(
        np.unique(copies[0], return_inverse=True)[1], np.unique(copies[1], return_inverse=True)[1]
    )
    order = list(GroupedShuffleSampler(groups, seed=1))
    assert sorted(order) == list(range(len(train)))


def test_the_mix_is_part_of_the_data_identity_and_a_resume_checks_it(
    mixed: HighDDataModule, plain: HighDDataModule
) -> None:
    identity = mixed.data_identity()
    assert identity["counterfactual_mix"] == {"roots": [str(ROOT)], "repeat": 3}
    assert "counterfactual_mix" not in plain.data_identity()
    assert check_resume_data(Path("last.ckpt"), identity, dict(identity), False) == []
    with pytest.raises(CheckpointMismatchError, match="data.counterfactual_mix: trained with"):
        check_resume_data(Path("last.ckpt"), identity, plain.data_identity(), False)


def test_a_root_that_is_not_counterfactual_is_refused_naming_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigValueError) as info:
        check_mix_roots([str(bundled_root("highd"))], 1)
    assert "config data.counterfactual_mix" in format_error("epn-train", info.value)
    assert "manifest.csv is missing" in format_error("epn-train", info.value)
    with pytest.raises(ConfigValueError, match="data.counterfactual_repeat"):
        check_mix_roots([str(ROOT)], 0)
    assert check_mix_roots(str(ROOT), 2) == [ROOT]
    result = run_script(
        "epn-train", f"data.counterfactual_mix=[{tmp_path / 'none'}]", f"hydra.run.dir={tmp_path / 'run'}"
    )
    assert_refused(result, "epn-train", "config data.counterfactual_mix", "counterfactual roots")
    assert "epn-train: hint: no such directory" in result.stderr


def test_counterfactual_parts_read_each_world_once(tmp_path: Path, shared_cache_dir: Path) -> None:
    read: list[str] = []

    def world_arrays(world: Path) -> dict[str, np.ndarray]:
        read.append(world.name)
        module = HighDDataModule(root=str(world), cache_dir=str(shared_cache_dir))
        module.setup("test")
        assert module.arrays is not None
        return module.arrays

    parts = counterfactual_parts(ROOT, world_arrays)
    assert read == [FACTUAL_WORLD, *read_manifest(ROOT).interventions]
    assert [p.world for p in parts] == read


def test_training_with_the_mix_records_it(tmp_path: Path, shared_cache_dir: Path) -> None:
    run = tmp_path / "run"
    run_train(
        run, shared_cache_dir, *FAST, f"data.counterfactual_mix=[{ROOT}]", "data.counterfactual_repeat=2"
    )
    (path,) = (run / "checkpoints").glob("best-*.ckpt")
    trained_on = data_identity(torch.load(path, map_location="cpu", weights_only=True))
    assert trained_on is not None
    assert trained_on["counterfactual_mix"] == {"roots": [str(ROOT)], "repeat": 2}
    assert (run / "metrics.json").is_file()
