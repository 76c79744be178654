"""`epn-eval` on a checkpoint from a short training run, and checkpoint mismatch errors."""

import json
import subprocess
import sys
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch

from epn_lightning import testpass as evaluation
from epn_lightning.checkpoints import (
    CheckpointMismatchError,
    check_compatible,
    compare_data,
    data_identity,
    read_checkpoint,
    read_hyperparameters,
)
from epn_lightning.data.relations import FOLLOWER, SIDE
from epn_lightning.models import TrajectoryModule
from epn_lightning.report.figures import PREDICTIONS_SIZE_PX, RMSE_SIZE_PX
from epn_lightning.runs import examples_path
from epn_lightning.testing import synthetic_batch
from tests.run_helpers import FAST, png_size, run_train


@pytest.fixture(scope="module")
def trained_checkpoint(tmp_path_factory: pytest.TempPathFactory, shared_cache_dir: Path) -> Path:
    run_dir = tmp_path_factory.mktemp("train") / "pcs"
    run_train(run_dir, shared_cache_dir, *FAST, "logger=csv", "model=pcs_lstm_vam", "test_after_fit=false")
    return run_dir / "checkpoints" / "last.ckpt"


def run_eval(run_dir: Path, cache: Path, checkpoint: Path, *overrides: str) -> subprocess.CompletedProcess:
    """`epn-eval` of `checkpoint` into `run_dir` (1500 samples, 4 test batches) with `overrides`."""
    command = [
        sys.executable,
        "-m",
        "epn_lightning.evaluate",
        f"hydra.run.dir={run_dir}",
        f"paths.cache_dir={cache}",
        f"ckpt_path={checkpoint}",
        "data.limit_samples=1500",
        "trainer.limit_test_batches=4",
        *overrides,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


def test_eval_writes_every_output(tmp_path: Path, shared_cache_dir: Path, trained_checkpoint: Path) -> None:
    out = tmp_path / "eval"
    result = run_eval(out, shared_cache_dir, trained_checkpoint)
    assert result.returncode == 0, result.stderr[-4000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["model"] == "pcs_lstm_vam" and metrics["k"] == 6
    assert metrics["protocol"] == "best-of-6 (min ADE)" and metrics["dataset"] == "highd"
    assert metrics["samples"] == 4 * 64
    rmse_md = (out / "rmse.md").read_text()
    for horizon in ("1s", "2s", "3s", "4s", "5s"):
        assert f"{metrics['rmse'][horizon]:.2f}" in rmse_md
        ade_fde = f"{metrics['ade'][horizon]:.2f}/{metrics['fde'][horizon]:.2f}"
        assert ade_fde in (out / "ade_fde.md").read_text()
    assert (out / "rmse.csv").read_text().count("\n") >= 6
    assert png_size(out / "predictions.png") == PREDICTIONS_SIZE_PX
    assert png_size(out / "rmse_over_horizon.png") == RMSE_SIZE_PX
    # the same directory again: refused in one line before any work, the first results kept
    written = (out / "metrics.json").read_bytes()
    again = run_eval(out, shared_cache_dir, trained_checkpoint)
    assert again.returncode == 2 and "Traceback" not in again.stderr, again.stderr[-3000:]
    assert f"epn-eval: error: {out}: expected a new or empty run directory" in again.stderr
    assert (out / "metrics.json").read_bytes() == written


def test_eval_rejects_other_data_shape(
    tmp_path: Path, shared_cache_dir: Path, trained_checkpoint: Path
) -> None:
    result = run_eval(
        tmp_path / "bad", shared_cache_dir, trained_checkpoint, "data.preprocess.future_steps=20"
    )
    assert result.returncode != 0
    assert (
        "expected a checkpoint of the requested configuration, "
        "found future_steps: checkpoint 25, data config 20" in result.stderr
    )


def test_eval_rejects_other_variant(trained_checkpoint: Path) -> None:
    hparams = read_hyperparameters(trained_checkpoint)
    shape = {
        k: hparams[k] for k in ("history_steps", "future_steps", "sample_rate_hz", "grid_rows", "grid_cols")
    }
    check_compatible(trained_checkpoint, hparams, shape, "pcs_lstm_vam")
    with pytest.raises(CheckpointMismatchError, match="variant: checkpoint 'pcs_lstm_vam', requested 'epn'"):
        check_compatible(trained_checkpoint, hparams, shape, "epn")
    with pytest.raises(CheckpointMismatchError, match="grid_rows: checkpoint 25, data config 13"):
        check_compatible(trained_checkpoint, hparams, {**shape, "grid_rows": 13}, None)


def test_foreign_checkpoint_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.ckpt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, path)
    with pytest.raises(CheckpointMismatchError, match="no epn-lightning hyperparameters"):
        read_hyperparameters(path)
    (tmp_path / "garbage.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(
        CheckpointMismatchError,
        match="garbage.ckpt: expected a loadable epn-lightning checkpoint, found UnpicklingError",
    ):
        read_hyperparameters(tmp_path / "garbage.ckpt")


def test_eval_sampling_overrides(tmp_path: Path, shared_cache_dir: Path) -> None:
    """An EPN checkpoint evaluated with k = 3, sigma_T = 0 and no correction: metrics.json says
    best-of-3, and with z = 0 for every sample the 3 endpoints coincide (spread 0)."""
    train_dir = tmp_path / "epn"
    run_train(train_dir, shared_cache_dir, *FAST, "logger=csv", "model=epn", "test_after_fit=false")
    ckpt = train_dir / "checkpoints" / "last.ckpt"
    out = tmp_path / "eval"
    result = run_eval(
        out,
        shared_cache_dir,
        ckpt,
        "sampling.k=3",
        "sampling.sigma_t=0",
        "sampling.correction=false",
    )
    assert result.returncode == 0, result.stderr[-4000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["k"] == 3 and metrics["protocol"] == "best-of-3 (min ADE)"
    assert metrics["endpoint_spread"] == pytest.approx(0.0, abs=1e-5)


def test_eval_sampling_out_of_range_names_its_key(
    tmp_path: Path, shared_cache_dir: Path, checkpoint: Path
) -> None:
    """sampling.k=0 is refused in one line naming sampling.k (the model settings' own rule)."""
    result = run_eval(tmp_path / "bad", shared_cache_dir, checkpoint, "sampling.k=0")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "epn-eval: error: config sampling.k: expected an integer >= 1 (endpoint samples), found 0" in (
        result.stderr
    )


def test_eval_sampling_of_a_manoeuvre_model_is_refused(
    tmp_path: Path, shared_cache_dir: Path, trained_checkpoint: Path
) -> None:
    result = run_eval(tmp_path / "bad", shared_cache_dir, trained_checkpoint, "sampling.k=3")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert (
        "epn-eval: error: config sampling: expected sampling settings 'pcs_lstm_vam' accepts" in result.stderr
    )
    assert "k: only the CVAE (EPN) variants sample endpoints, not 'pcs_lstm_vam'" in result.stderr
    assert not (tmp_path / "bad" / "metrics.json").exists()


def test_eval_of_the_tested_checkpoint_repeats_the_training_test_pass(
    tmp_path: Path, shared_cache_dir: Path
) -> None:
    """epn-train's final test pass (best checkpoint, after 2 epochs) and epn-eval of that
    checkpoint with the same seed draw the same k samples: identical metrics.json."""
    train_dir = tmp_path / "epn"
    common = ["data.limit_samples=1500", "trainer.limit_test_batches=4", "seed=7"]
    run_train(train_dir, shared_cache_dir, *FAST, *common, "logger=csv", "model=epn", "trainer.max_epochs=2")
    (best,) = (train_dir / "checkpoints").glob("best-*.ckpt")
    out = tmp_path / "eval"
    result = run_eval(out, shared_cache_dir, best, *common)
    assert result.returncode == 0, result.stderr[-4000:]
    trained = json.loads((train_dir / "metrics.json").read_text())
    assert json.loads((out / "metrics.json").read_text()) == trained
    assert trained["endpoint_spread"] > 0


def test_checkpoint_records_its_data(trained_checkpoint: Path) -> None:
    identity = data_identity(read_checkpoint(trained_checkpoint))
    assert identity is not None
    assert identity["dataset"] == "highd" and identity["root"].endswith("sample_data/highd")
    assert identity["preprocess"]["history_steps"] == 15 and identity["preprocess"]["grid"]["rows"] == 25
    assert identity["split"] == {"split": [0.7, 0.1, 0.2], "split_seed": 0, "split_by": "vehicle"}
    assert identity["cache_key"].startswith("highd-")


def test_compare_data_refuses_sample_settings_and_notes_the_rest() -> None:
    trained = {
        "dataset": "ngsim",
        "root": "/data/ngsim",
        "preprocess": {"history_steps": 15, "grid": {"rows": 25, "cell_length_ft": 8.0}, "max_targets": 8},
        "split": {"split": [0.7, 0.1, 0.2], "split_seed": 0},
    }
    same = compare_data(trained, trained)
    assert same == ([], [])
    other = {
        "dataset": "highd",
        "root": "/data/highd",
        "preprocess": {"history_steps": 10, "grid": {"rows": 25, "cell_length_ft": 15.0}, "max_targets": 4},
        "split": {"split": [0.7, 0.1, 0.2], "split_seed": 3},
    }
    refusals, notes = compare_data(trained, other)
    assert refusals == [
        "data.preprocess.grid.cell_length_ft: trained with 8.0, data config 15.0",
        "data.preprocess.history_steps: trained with 15, data config 10",
    ]
    assert notes == [
        "dataset: trained on 'ngsim', evaluating on 'highd'",
        "root: trained on '/data/ngsim', evaluating on '/data/highd'",
        "data.preprocess.max_targets: trained with 8, data config 4",
        "data.preprocess.split_seed: trained with 0, data config 3",
    ]


def test_eval_refuses_other_preprocessing_and_states_other_split(
    tmp_path: Path, shared_cache_dir: Path, trained_checkpoint: Path
) -> None:
    refused = run_eval(
        tmp_path / "smoothed", shared_cache_dir, trained_checkpoint, "data.preprocess.kinematics=smoothed"
    )
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert (
        f"epn-eval: error: {trained_checkpoint}: expected a checkpoint trained with the data config's sample "
        "settings, found data.preprocess.kinematics: trained with 'raw', data config 'smoothed'"
        in refused.stderr
    )
    out = tmp_path / "resplit"
    result = run_eval(out, shared_cache_dir, trained_checkpoint, "data.preprocess.split_seed=3")
    assert result.returncode == 0, result.stderr[-4000:]
    assert (
        "epn-eval: warning: evaluating on other data than trained on: "
        "data.preprocess.split_seed: trained with 0, data config 3" in result.stderr
    )
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["trained_on"]["split"]["split_seed"] == 0
    assert metrics["evaluated_on"]["split"]["split_seed"] == 3
    assert metrics["trained_on"]["cache_key"] != metrics["evaluated_on"]["cache_key"]


def test_eval_ckpt_path_last_in_a_run_directory(
    tmp_path: Path, shared_cache_dir: Path, trained_checkpoint: Path
) -> None:
    run_dir = trained_checkpoint.parent.parent
    command = [
        sys.executable,
        "-m",
        "epn_lightning.evaluate",
        f"hydra.run.dir={tmp_path / 'eval'}",
        f"paths.cache_dir={shared_cache_dir}",
        "data.limit_samples=300",
        "trainer.limit_test_batches=1",
        "ckpt_path=last",
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=run_dir)
    assert result.returncode == 0, result.stderr[-4000:]
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert metrics["model"] == "pcs_lstm_vam" and metrics["trained_on"] == metrics["evaluated_on"]


class CountingLoader:
    """Test batches that count how many batches are drawn from them (Lightning's own check
    calls iter() once without drawing any)."""

    def __init__(self, batches: list) -> None:
        self.batches, self.drawn = batches, 0

    def __iter__(self):
        for batch in self.batches:
            self.drawn += 1
            yield batch

    def __len__(self) -> int:
        return len(self.batches)


class OnlyTestSplit(L.LightningDataModule):
    def __init__(self, loader: CountingLoader) -> None:
        super().__init__()
        self.loader = loader

    def test_dataloader(self) -> CountingLoader:
        return self.loader


def labelled_batches() -> list:
    """Three batches of 4: lane keep first in batch 0, left change and follower first in batch 1
    (samples 0 and 1), right change only in batch 2 (sample 1)."""
    lat = [[0, 0, 0, 0], [1, 1, 0, 0], [0, 2, 2, 1]]
    relation = [[SIDE] * 4, [SIDE, FOLLOWER, SIDE, FOLLOWER], [FOLLOWER] * 4]
    batches = []
    for seed, (lat_label, rel) in enumerate(zip(lat, relation, strict=True)):
        batch = synthetic_batch(4, 15, seed=seed)
        batch.lat_label, batch.relation = torch.tensor(lat_label), torch.tensor(rel)
        batches.append(batch)
    return batches


def quiet_trainer() -> L.Trainer:
    return L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )


def test_predictions_png_shows_samples_of_the_test_pass(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """evaluate_on_test draws each test batch once (in the test pass) and draws the first sample
    of each kind that pass saw, with the ego's own history from the batch; the extra forwards
    leave the test pass's latent draws, hence its metrics, as they are without them."""
    batches = labelled_batches()
    model = TrajectoryModule("epn")
    torch.manual_seed(0)
    (plain,) = quiet_trainer().test(model, CountingLoader(batches), verbose=False)

    drawn: list = []
    draw = evaluation.plot_predictions
    monkeypatch.setattr(evaluation, "plot_predictions", lambda path, ex: drawn.append(ex) or draw(path, ex))
    loader = CountingLoader(batches)
    torch.manual_seed(0)
    payload = evaluation.evaluate_on_test(
        quiet_trainer(), model, OnlyTestSplit(loader), tmp_path, "synthetic"
    )
    assert loader.drawn == len(batches)  # one pass: the test's
    assert payload["rmse"]["5s"] == pytest.approx(plain["test/rmse_5s"], rel=1e-6)
    assert png_size(tmp_path / "predictions.png") == PREDICTIONS_SIZE_PX
    assert not examples_path(tmp_path).exists()
    (examples,) = drawn
    titles = ["left lane change", "lane keep", "right lane change", "follower: recorded and braking plan"]
    assert [e.title for e in examples] == titles
    for example, (b, i) in zip(examples, [(1, 0), (0, 0), (2, 1), (1, 1)], strict=True):
        np.testing.assert_allclose(example.hist, batches[b].hist[i].numpy(), err_msg=example.title)
        np.testing.assert_allclose(example.ego_hist, batches[b].ego_hist[i].numpy(), err_msg=example.title)
        np.testing.assert_allclose(example.plan, batches[b].plan[i].numpy(), err_msg=example.title)
        assert example.preds.shape == (6, 25, 2)
    assert examples[3].alt_preds.shape == (6, 25, 2) and examples[3].alt_plan.shape == (25, 2)
    assert [e.alt_preds is None for e in examples] == [True, True, True, False]
