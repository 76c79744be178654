"""A resumed run trusts no file its checkpoint names: the restored ModelCheckpoint state may only
point inside the run's checkpoints/ directory, and the best checkpoint is tested with
weights_only=True."""

import pickle
from pathlib import Path

import pytest
import torch

from epn_lightning.callbacks import RunCheckpoint
from epn_lightning.checkpoints import CheckpointMismatchError
from epn_lightning.errors import ConfigValueError, EmptySplitError, InputFileError, UserError
from tests.run_helpers import FAST, run_train
from tests.test_cli_errors import _Payload, assert_refused, run_script


def _state(dirpath: Path, **paths: object) -> dict:
    state = {
        "monitor": "val/ade_5s",
        "best_model_score": torch.tensor(1.0),
        "best_model_path": str(dirpath / "best-epoch00.ckpt"),
        "current_score": torch.tensor(1.0),
        "dirpath": str(dirpath),
        "best_k_models": {str(dirpath / "best-epoch00.ckpt"): torch.tensor(1.0)},
        "kth_best_model_path": str(dirpath / "best-epoch00.ckpt"),
        "kth_value": torch.tensor(1.0),
        "last_model_path": "",
    }
    state.update(paths)
    return state


@pytest.mark.parametrize("key", ["best_model_path", "kth_best_model_path", "last_model_path"])
def test_a_restored_path_outside_the_run_is_refused(tmp_path: Path, key: str) -> None:
    dirpath = tmp_path / "run" / "checkpoints"
    callback = RunCheckpoint(dirpath=dirpath, monitor="val/ade_5s")
    evil = tmp_path / "elsewhere" / "evil.ckpt"
    with pytest.raises(CheckpointMismatchError, match=r"evil.ckpt: expected a checkpoint of this run inside"):
        callback.load_state_dict(_state(dirpath, **{key: str(evil)}))
    assert callback.best_model_path == ""  # nothing was restored


def test_a_restored_best_k_entry_outside_the_run_is_refused(tmp_path: Path) -> None:
    dirpath = tmp_path / "checkpoints"
    callback = RunCheckpoint(dirpath=dirpath, monitor="val/ade_5s")
    state = _state(dirpath, best_k_models={"/etc/passwd": torch.tensor(0.5)})
    with pytest.raises(CheckpointMismatchError, match="/etc/passwd: expected a checkpoint of this run"):
        callback.load_state_dict(state)


def test_a_symbolic_link_out_of_the_run_is_refused(tmp_path: Path) -> None:
    dirpath = tmp_path / "checkpoints"
    dirpath.mkdir()
    (tmp_path / "outside.ckpt").write_bytes(b"")
    (dirpath / "best-epoch00.ckpt").symlink_to(tmp_path / "outside.ckpt")
    callback = RunCheckpoint(dirpath=dirpath, monitor="val/ade_5s")
    with pytest.raises(CheckpointMismatchError, match="best-epoch00.ckpt: expected a checkpoint of this run"):
        callback.load_state_dict(_state(dirpath))


def test_paths_inside_the_run_are_restored(tmp_path: Path) -> None:
    dirpath = tmp_path / "checkpoints"
    callback = RunCheckpoint(dirpath=dirpath, monitor="val/ade_5s")
    callback.load_state_dict(_state(dirpath))
    assert callback.best_model_path == str(dirpath / "best-epoch00.ckpt")
    assert callback.best_model_score == pytest.approx(1.0)


def test_the_state_key_is_model_checkpoints(tmp_path: Path) -> None:
    """Checkpoints written with Lightning's ModelCheckpoint keep restoring into RunCheckpoint."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    ours = RunCheckpoint(dirpath=tmp_path, monitor="val/ade_5s", mode="min")
    theirs = ModelCheckpoint(dirpath=tmp_path, monitor="val/ade_5s", mode="min")
    assert ours.state_key == theirs.state_key and ours.state_key.startswith("ModelCheckpoint{")


@pytest.mark.parametrize(
    "error",
    [
        ConfigValueError("model.num_modes", "an integer >= 1", 0, hint="try 6"),
        InputFileError("/data/x.csv", "a readable file", found="permission denied"),
        EmptySplitError("data.root", "samples in the test split"),
        CheckpointMismatchError("a.ckpt", "a checkpoint", found="a list"),
    ],
)
def test_user_errors_survive_pickling(error: UserError) -> None:
    """What joblib and submitit do with a refused job's exception."""
    copy = pickle.loads(pickle.dumps(error))
    assert type(copy) is type(error)
    assert str(copy) == str(error) and copy.hint == error.hint and copy.where == error.where
    if isinstance(error, ConfigValueError):
        assert copy.key == error.key


def test_resume_refuses_a_best_path_named_outside_the_run(
    tmp_path: Path, shared_cache_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A clean last.ckpt whose ModelCheckpoint state names a malicious file elsewhere: resuming
    stops with one line naming that file, and the payload never runs, even with torch's
    weights_only default switched off."""
    run_dir = tmp_path / "run"
    common = [*FAST, "logger=csv", "model=epn_r", "seed=3"]
    run_train(run_dir, shared_cache_dir, *common, "trainer.max_epochs=1", "test_after_fit=false")
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.ckpt"
    torch.save({"hyper_parameters": {"variant": "epn_r"}, "state_dict": {}, "x": _Payload(marker)}, evil)
    last = run_dir / "checkpoints" / "last.ckpt"
    checkpoint = torch.load(last, weights_only=True)
    for state in checkpoint["callbacks"].values():
        if "best_model_path" in state and state.get("monitor"):
            state["best_model_path"] = str(evil)
    torch.save(checkpoint, last)

    result = run_script(
        "epn-train",
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={shared_cache_dir}",
        f"paths.log_dir={tmp_path}",
        *common,
        "trainer.max_epochs=2",
        "ckpt_path=last",
        env={"TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD": "1"},
    )
    assert_refused(result, "epn-train", str(evil), "expected a checkpoint of this run inside")
    assert not marker.exists()
    assert f"Restoring states from {evil}" not in result.stdout + result.stderr


def test_the_best_checkpoint_to_test_must_be_in_the_run(tmp_path: Path) -> None:
    """train.test_checkpoint, the second guard, for a checkpoint callback other than ours."""
    from types import SimpleNamespace

    from epn_lightning.train import test_checkpoint

    outside = tmp_path / "other" / "best.ckpt"
    outside.parent.mkdir()
    torch.save({"state_dict": {}}, outside)
    trainer = SimpleNamespace(checkpoint_callback=SimpleNamespace(best_model_path=str(outside)))
    with pytest.raises(CheckpointMismatchError, match="best.ckpt: expected the best checkpoint of this run"):
        test_checkpoint(trainer, tmp_path / "run")
    inside = tmp_path / "run" / "checkpoints" / "best.ckpt"
    inside.parent.mkdir(parents=True)
    torch.save({"state_dict": {}}, inside)
    trainer.checkpoint_callback.best_model_path = str(inside)
    assert test_checkpoint(trainer, tmp_path / "run") == str(inside.resolve())
    trainer.checkpoint_callback.best_model_path = ""
    assert test_checkpoint(trainer, tmp_path / "run") is None


def test_a_malicious_pickle_is_named_as_such_without_torchs_advice(tmp_path: Path) -> None:
    """torch's refusal suggests weights_only=False, which would run the payload; the hint of a
    pickled object is not the truncated file's."""
    from epn_lightning.checkpoints import read_checkpoint

    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "x": _Payload(tmp_path / "ran")}, evil)
    with pytest.raises(CheckpointMismatchError) as refused:
        read_checkpoint(evil)
    text = f"{refused.value}\n{refused.value.hint}"
    assert "found a pickled object that is not tensors and plain values (GLOBAL " in text
    assert "weights_only" not in text and "truncated" not in text and "\x1b" not in text
    assert "never unpickled" in (refused.value.hint or "")
    truncated = tmp_path / "truncated.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(1000)}}, truncated)
    truncated.write_bytes(truncated.read_bytes()[:300])
    with pytest.raises(CheckpointMismatchError) as cut:
        read_checkpoint(truncated)
    assert (cut.value.hint or "").startswith("a truncated file")
    assert not (tmp_path / "ran").exists()
