"""A resume continues the same model on the same data: another variant, other parameter shapes
or other sample settings are refused; another dataset or root only with resume.allow_other_data."""

import copy
from pathlib import Path
from typing import Any

import pytest
import torch

from epn_lightning.checkpoints import CheckpointMismatchError, check_resume_data, check_resume_model
from epn_lightning.errors import format_error
from tests.run_helpers import FAST
from tests.test_cli_errors import assert_refused, run_script

CKPT = Path("/runs/a/checkpoints/last.ckpt")


def identity(**changes: Any) -> dict[str, Any]:
    """A data identity as TrajectoryDataModule.data_identity writes it, with `changes`."""
    value: dict[str, Any] = {
        "dataset": "highd",
        "root": "/data/highd",
        "preprocess": {"history_steps": 15, "future_steps": 25, "grid": {"rows": 25}, "max_targets": 8},
        "split": {"split": [0.7, 0.1, 0.2], "split_seed": 0, "split_by": "recording"},
        "cache_key": "highd-abc",
    }
    for key, new in changes.items():
        if key in value:
            value[key] = new
        else:
            value["preprocess"][key] = new
    return value


def test_the_same_data_resumes_without_a_note() -> None:
    assert check_resume_data(CKPT, identity(), copy.deepcopy(identity()), False) == []


def test_another_dataset_and_root_are_refused_naming_both() -> None:
    with pytest.raises(CheckpointMismatchError) as info:
        check_resume_data(CKPT, identity(), identity(dataset="ngsim", root="/data/ngsim"), False)
    assert format_error("epn-train", info.value) == (
        "epn-train: error: /runs/a/checkpoints/last.ckpt: expected a checkpoint to resume trained on "
        "the same data, found dataset: trained on 'highd', resuming on 'ngsim'; root: trained on "
        "'/data/highd', resuming on '/data/ngsim'\nepn-train: hint: resume with the run's data settings, "
        "or set resume.allow_other_data=true to continue training on other data"
    )


def test_allow_other_data_lets_another_root_and_split_through_as_notes() -> None:
    other = identity(root="/data/highd2", max_targets=6)
    other["split"]["split_seed"] = 1
    assert check_resume_data(CKPT, identity(), other, True) == [
        "root: trained on '/data/highd', resuming on '/data/highd2'",
        "data.preprocess.max_targets: trained with 8, data config 6",
        "data.preprocess.split_seed: trained with 0, data config 1",
    ]
    with pytest.raises(CheckpointMismatchError, match="split_seed: trained with 0, data config 1"):
        check_resume_data(CKPT, identity(), other, False)


def test_other_sample_settings_are_refused_even_when_other_data_are_allowed() -> None:
    other = identity(dataset="ngsim", history_steps=10, grid={"rows": 13})
    with pytest.raises(CheckpointMismatchError) as info:
        check_resume_data(CKPT, identity(), other, True)
    assert str(info.value) == (
        "/runs/a/checkpoints/last.ckpt: expected a checkpoint to resume trained with the data config's "
        "sample settings, found data.preprocess.grid.rows: trained with 25, data config 13; "
        "data.preprocess.history_steps: trained with 15, data config 10"
    )


def test_a_checkpoint_without_a_data_record_is_a_note() -> None:
    assert check_resume_data(CKPT, None, identity(), False) == [
        f"{CKPT} does not record its training data (written before epn-lightning stored it)"
    ]


def test_another_variant_or_other_parameter_shapes_are_refused() -> None:
    state = {"head.weight": torch.zeros(4, 3), "head.bias": torch.zeros(4)}
    checkpoint = {"hyper_parameters": {"variant": "epn"}, "state_dict": state}
    check_resume_model(CKPT, checkpoint, "epn", {k: v.clone() for k, v in state.items()})
    with pytest.raises(CheckpointMismatchError) as info:
        check_resume_model(CKPT, checkpoint, "epn_r", state)
    assert (
        str(info.value)
        == f"{CKPT}: expected a checkpoint of the model to resume ('epn_r'), found a checkpoint of 'epn'"
    )
    model = {"head.weight": torch.zeros(5, 3), "tail.bias": torch.zeros(4)}
    with pytest.raises(CheckpointMismatchError) as info:
        check_resume_model(CKPT, checkpoint, "epn", model)
    assert (
        info.value.found
        == "tail.bias missing; head.bias unexpected; head.weight: checkpoint [4, 3], model [5, 3]"
    )


def test_resume_with_another_variants_checkpoint_is_one_line(tmp_path: Path, shared_cache_dir: Path) -> None:
    """The issue's reproduction: before the fix a RuntimeError traceback with rc 1."""
    other = tmp_path / "epn.ckpt"
    torch.save({"hyper_parameters": {"variant": "epn"}, "state_dict": {"w": torch.zeros(2)}}, other)
    result = run_script(
        "epn-train",
        f"hydra.run.dir={tmp_path / 'run'}",
        f"paths.cache_dir={shared_cache_dir}",
        f"paths.log_dir={tmp_path}",
        *FAST,
        "logger=csv",
        "model=epn_r",
        f"ckpt_path={other}",
    )
    line = assert_refused(result, "epn-train", str(other), "found a checkpoint of 'epn'")
    expected = "expected a checkpoint of the model to resume ('epn_r'), found a checkpoint of 'epn'"
    assert line == f"epn-train: error: {other}: {expected}"
    assert "epn-train: hint: resume with model=epn, or start a new run for 'epn_r'" in result.stderr
