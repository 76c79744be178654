"""model.compile: the decoders' recurrence as one torch.compile program at inference, against
the eager steps (float tolerance), training untouched, and the switches that set it."""

import pytest
import torch

from epn_lightning.benchmarks.whatif import candidate_plans, plans_unchecked, synthetic_scene
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.decoders import TrajectoryDecoder, _states, compiled_states, lstm_constant_input
from epn_lightning.predict import Predictor
from epn_lightning.testing import synthetic_batch


def test_the_compiled_recurrence_equals_the_eager_one_and_nn_lstm() -> None:
    torch.manual_seed(5)
    lstm = torch.nn.LSTM(7, 16, batch_first=True)
    for rows in (60, 133):  # dynamic in M: the second size reuses the program
        x = torch.randn(rows, 7)  # (M, I)
        gates = x @ lstm.weight_ih_l0.t() + lstm.bias_ih_l0 + lstm.bias_hh_l0  # (M, 64)
        with torch.no_grad():
            expected, _ = lstm(x.unsqueeze(1).expand(-1, 9, -1))  # (M, 9, 16)
            eager = lstm_constant_input(lstm, gates, 9)
            got = compiled_states()(gates, lstm.weight_hh_l0.t(), 9)
        torch.testing.assert_close(got, expected, atol=1e-6, rtol=1e-5)
        torch.testing.assert_close(got, eager, atol=1e-6, rtol=1e-5)
    with torch.no_grad():  # one graph, no break: no step falls back to eager
        explained = torch._dynamo.explain(_states)(gates, lstm.weight_hh_l0.t(), 9)
    assert explained.graph_count == 1 and explained.graph_break_count == 0


def test_a_compiled_module_predicts_as_the_eager_one_and_trains_the_same() -> None:
    torch.manual_seed(0)
    eager = TrajectoryModule("epn").eval()
    compiled = TrajectoryModule("epn", compile=True).eval()
    compiled.load_state_dict(eager.state_dict())
    decoders = [m for m in compiled.modules() if isinstance(m, TrajectoryDecoder)]
    assert decoders and all(d.compiled for d in decoders) and compiled.compiled and not eager.compiled
    assert compiled.hparams["compile"] is True
    batch = synthetic_batch(16, 4, seed=1)  # 16 x k = 96 decoder rows: the gates path
    with torch.no_grad():
        torch.manual_seed(3)
        expected, _ = eager(batch)
        torch.manual_seed(3)
        got, _ = compiled(batch)
    torch.testing.assert_close(got, expected, atol=1e-4, rtol=1e-5)
    scene = synthetic_scene()
    plans = candidate_plans(scene, 4)
    with plans_unchecked():
        a = Predictor(eager).predict(scene, plans, seed=0).trajectories
        b = Predictor(compiled).predict(scene, plans, seed=0).trajectories
    torch.testing.assert_close(b, a, atol=1e-4, rtol=1e-5)
    # training steps stay eager: the same loss and gradients, exactly
    eager.train(), compiled.train()
    grads = []
    for module in (eager, compiled):
        torch.manual_seed(4)
        loss, _ = module.compute_loss(batch)
        loss.backward()
        grads.append([p.grad.clone() for p in module.parameters() if p.grad is not None])
    assert len(grads[0]) == len(grads[1]) > 0
    assert all(torch.equal(g, h) for g, h in zip(*grads, strict=True))


def test_predictor_and_eval_switches_set_it() -> None:
    module = TrajectoryModule("pcs_lstm")
    assert not module.compiled
    Predictor(module, compile=True)
    assert module.compiled
    Predictor(module)  # None keeps it
    assert module.compiled
    Predictor(module, compile=False)
    assert not module.compiled


@pytest.mark.parametrize("value", ["yes", 1])
def test_eval_refuses_a_compile_value_that_is_not_a_switch(value: object) -> None:
    from omegaconf import OmegaConf

    from epn_lightning.errors import ConfigValueError
    from epn_lightning.evaluate import apply_compile_setting

    with pytest.raises(ConfigValueError, match=r"model\.compile.*true, false or null"):
        apply_compile_setting(TrajectoryModule("pcs_lstm"), OmegaConf.create({"model": {"compile": value}}))
