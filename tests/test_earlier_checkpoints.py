"""Checkpoints written before the model API was redesigned (tests/data/, by the code of that
commit) load and predict as they did: the same batch, the same latent draws, the same output."""

from pathlib import Path

import pytest
import torch

from epn_lightning.checkpoints import load_module, read_hyperparameters
from epn_lightning.testing import synthetic_batch

DATA = Path(__file__).parent / "data"
EXPECTED = torch.load(DATA / "expected.pt", weights_only=True)
CASES = sorted(EXPECTED["expected"])


def test_every_written_case_is_checked() -> None:
    assert sorted(p.stem for p in DATA.glob("*.ckpt")) == CASES
    assert {"epn", "epn_causal", "epn_plan_informed", "pcs_lstm", "plan_following"} <= set(CASES)


@pytest.mark.parametrize("name", CASES)
def test_an_earlier_checkpoint_predicts_as_when_it_was_written(name: str) -> None:
    model = load_module(DATA / f"{name}.ckpt").eval()
    batch = synthetic_batch(batch_size=EXPECTED["batch_size"], seed=EXPECTED["batch_seed"])
    torch.manual_seed(EXPECTED["predict_seed"])
    with torch.no_grad():
        pred, probs = model(batch)
    expected = EXPECTED["expected"][name]
    torch.testing.assert_close(pred, expected["pred"], rtol=1e-5, atol=1e-5)
    if expected["probs"] is None:
        assert probs is None
    else:
        torch.testing.assert_close(probs, expected["probs"], rtol=1e-5, atol=1e-5)


def test_the_earlier_checkpoints_carry_the_settings_since_retired() -> None:
    """They were written with kl_free_bits, mean_endpoint_weight, prior_loss_weight and
    switches among their hyperparameters, so the loading above covers those keys."""
    hparams = read_hyperparameters(DATA / "epn.ckpt")
    assert {"kl_free_bits", "mean_endpoint_weight", "prior_loss_weight", "switches"} <= set(hparams)
    assert "plan_frame" in hparams["net"]
