"""Ego plans at evaluation (recorded, constant velocity, brake) and the plan shift they cause."""

import math

import lightning as L
import pytest
import torch
from torch.utils.data import DataLoader

from epn_lightning.data.relations import FOLLOWER, SIDE
from epn_lightning.models import TrajectoryModule
from epn_lightning.plans import along_path, apply_plan, braking_distance, braking_plan, constant_velocity_plan
from epn_lightning.report.metrics_json import build_metrics_json
from epn_lightning.testing import synthetic_batch


def test_braking_distance_by_hand() -> None:
    """15 m/s at -3 m/s^2 stops after 5 s: 13.5 m at 1 s, 37.5 m from 5 s on; 0 m/s stays."""
    d = braking_distance(torch.tensor([15.0, 0.0]), 30, 5.0, 3.0)
    assert float(d[0, 4]) == pytest.approx(13.5)
    assert float(d[0, 24]) == pytest.approx(37.5) and float(d[0, 29]) == pytest.approx(37.5)
    assert float(d[0, 0]) == pytest.approx(15 * 0.2 - 1.5 * 0.04)
    assert torch.all(d[1] == 0)


def test_along_path_corners_and_end() -> None:
    path = torch.tensor([[[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]])  # L-shaped, 7 m long
    points = along_path(path, torch.tensor([[0.0, 1.5, 5.0, 7.0, 20.0]]))
    expected = torch.tensor([[[0.0, 0.0], [1.5, 0.0], [3.0, 2.0], [3.0, 4.0], [3.0, 4.0]]])
    torch.testing.assert_close(points, expected)


def straight_ego(batch, speed_per_step: float = 4.0, x: float = 3.0, y: float = 20.0):
    """The ego at (x, y) at t on a straight line along +y, `speed_per_step` m per 0.2 s step."""
    b = batch.batch_size
    k = torch.arange(-14, 1, dtype=torch.float32)
    tau = torch.arange(1, 26, dtype=torch.float32)
    batch.ego_hist = torch.stack([torch.full_like(k, x), y + speed_per_step * k], -1).expand(b, 15, 2).clone()
    batch.plan = torch.stack([torch.full_like(tau, x), y + speed_per_step * tau], -1).expand(b, 25, 2).clone()
    batch.ego_speed = torch.full((b,), speed_per_step * 5.0)
    return batch


def test_constant_velocity_plan_by_hand() -> None:
    hist = torch.zeros(1, 15, 2)
    hist[0, -2] = torch.tensor([1.0, 8.0])
    hist[0, -1] = torch.tensor([1.0, 10.0])
    plan = constant_velocity_plan(hist, 25)
    assert plan.shape == (1, 25, 2)
    torch.testing.assert_close(plan[0, 4], torch.tensor([1.0, 20.0]))
    torch.testing.assert_close(plan[0, 24], torch.tensor([1.0, 60.0]))


def test_braking_plan_on_the_recorded_path() -> None:
    """Ego at (3, 20) recorded at 20 m/s, told it is at 15 m/s and brakes at 3 m/s^2:
    13.5 m down its path at 1 s, 37.5 m from 5 s on."""
    batch = straight_ego(synthetic_batch(1, 1))
    batch.ego_speed = torch.tensor([15.0])
    plan = braking_plan(batch.ego_hist, batch.plan, batch.ego_speed, 5.0)
    torch.testing.assert_close(plan[0, 4], torch.tensor([3.0, 33.5]))
    torch.testing.assert_close(plan[0, 24], torch.tensor([3.0, 57.5]))
    braked = apply_plan(batch, "brake", 5.0)
    assert torch.equal(braked.plan, plan) and torch.equal(braked.fut, batch.fut)
    assert apply_plan(batch, "recorded", 5.0) is batch
    with pytest.raises(ValueError, match="unknown plan"):
        apply_plan(batch, "stop", 5.0)


def _test(model: TrajectoryModule, batch) -> dict[str, float]:
    trainer = L.Trainer(
        accelerator="cpu", logger=False, enable_progress_bar=False, enable_model_summary=False
    )
    (result,) = trainer.test(
        model, DataLoader([batch], batch_size=1, collate_fn=lambda x: x[0]), verbose=False
    )
    return result


def test_plan_shift_of_plan_following_under_brake() -> None:
    """A follower 20 m behind an ego at 20 m/s: told the ego brakes, plan following moves back;
    a side target (lane keeping) does not move."""
    batch = straight_ego(synthetic_batch(2, 1))
    k = torch.arange(-14, 1, dtype=torch.float32)
    batch.hist = torch.stack([torch.zeros(15), 4.0 * k], -1).expand(2, 15, 2).clone()
    batch.relation = torch.tensor([FOLLOWER, SIDE])
    model = TrajectoryModule("plan_following")
    recorded = model(batch)[0]
    braked = model(apply_plan(batch, "brake", 5.0))[0]
    expected = float(braked[0, 0, 24, 1] - recorded[0, 0, 24, 1])
    assert expected < -10.0
    model.set_eval_plan("brake")
    result = _test(model, batch)
    assert result["test/plan_shift/follower/longitudinal_5s"] == pytest.approx(expected, rel=1e-5)
    assert result["test/plan_shift/side/longitudinal_5s"] == 0.0
    assert math.isnan(result["test/plan_shift/leader/longitudinal_5s"])
    payload = build_metrics_json(
        result, "best_of_k", 1, None, "plan_following", "highd", prefix="test/", plan="brake"
    )
    assert payload["plan"] == "brake"
    assert payload["plan_shift"]["follower"]["longitudinal_5s"] == pytest.approx(expected, rel=1e-5)
    assert payload["plan_shift"]["leader"]["longitudinal_5s"] is None


def test_a_plan_equal_to_the_recorded_one_shifts_nothing() -> None:
    """EPN under plan=constant_velocity for an ego at constant velocity (the same plan): the
    reference pass draws the same latent samples, so the shift is exactly 0 and the metrics are
    those of plan=recorded."""
    batch = straight_ego(synthetic_batch(4, 3))
    model = TrajectoryModule("epn")
    torch.manual_seed(0)
    recorded = _test(model, batch)
    model.set_eval_plan("constant_velocity")
    torch.manual_seed(0)
    changed = _test(model, batch)
    assert changed["test/plan_shift/follower/longitudinal_5s"] == 0.0 or math.isnan(
        changed["test/plan_shift/follower/longitudinal_5s"]
    )
    shifts = [v for k, v in changed.items() if k.startswith("test/plan_shift/") and not math.isnan(v)]
    assert shifts and all(v == 0.0 for v in shifts)
    assert changed["test/rmse_5s"] == recorded["test/rmse_5s"]
    assert "test/plan_shift/side/longitudinal_5s" not in recorded


def test_the_follower_example_is_drawn_under_both_plans() -> None:
    """prediction_examples adds the first follower, predicted under the recorded and the braking plan."""
    from epn_lightning.evaluation import prediction_examples

    batch = straight_ego(synthetic_batch(2, 1))
    k = torch.arange(-14, 1, dtype=torch.float32)
    batch.hist = torch.stack([torch.zeros(15), 4.0 * k], -1).expand(2, 15, 2).clone()
    batch.relation = torch.tensor([SIDE, FOLLOWER])
    batch.lat_label = torch.tensor([0, 0])
    examples = prediction_examples(TrajectoryModule("plan_following"), [batch])
    assert [e.title for e in examples] == ["lane keep", "follower: recorded and braking plan"]
    follower = examples[1]
    assert follower.alt_preds.shape == follower.preds.shape == (1, 25, 2)
    assert follower.alt_preds[0, -1, 1] < follower.preds[0, -1, 1] - 10.0
    assert follower.alt_plan[-1, 1] < follower.plan[-1, 1]
