"""Ego plans at evaluation (recorded, constant velocity, brake) and the plan shift they cause."""

import math

import lightning as L
import numpy as np
import pandas as pd
import pytest
import torch
from torch.utils.data import DataLoader

from epn_lightning.data.batch import WhatIfBatch
from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.relations import FOLLOWER, SIDE
from epn_lightning.errors import ConfigValueError, InputFileError
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.plan.causal import REACTION_GATE_M, causal_plan, reacts_to_plan
from epn_lightning.plans import (
    LANE_WIDTH_M,
    accelerating_plan,
    along_path,
    apply_plan,
    braking_distance,
    braking_plan,
    constant_velocity_plan,
    lane_change_plan,
    lane_change_profile,
    make_plan,
    read_plans_csv,
    write_plans_csv,
)
from epn_lightning.report.metrics_json import build_metrics_json
from epn_lightning.testing import synthetic_batch
from epn_lightning.testpass import TestPassValues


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
    values = TestPassValues()
    trainer = L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[values],
    )
    (result,) = trainer.test(
        model, DataLoader([batch], batch_size=1, collate_fn=lambda x: x[0]), verbose=False
    )
    return {**result, **values.values}  # the breakdown and plan shift of the test pass


def test_plan_shift_of_plan_following_under_brake() -> None:
    """A follower 20 m behind an ego at 20 m/s, straight behind it: told the ego brakes, plan
    following moves back; a side target (lane keeping) does not move."""
    batch = straight_ego(synthetic_batch(2, 1), x=0.0)
    k = torch.arange(-14, 1, dtype=torch.float32)
    batch.hist = torch.stack([torch.zeros(15), 4.0 * k], -1).expand(2, 15, 2).clone()
    batch.relation = torch.tensor([FOLLOWER, SIDE])
    model = TrajectoryModule("plan_following")
    recorded = model(batch)[0]
    braked = model(apply_plan(batch, "brake", 5.0))[0]
    expected = float(braked[0, 0, 24, 1] - recorded[0, 0, 24, 1])
    assert expected < -10.0
    result = _test(model, apply_plan(batch, "brake", 5.0))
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
    torch.manual_seed(0)
    changed = _test(model, apply_plan(batch, "constant_velocity", 5.0))
    assert changed["test/plan_shift/follower/longitudinal_5s"] == 0.0 or math.isnan(
        changed["test/plan_shift/follower/longitudinal_5s"]
    )
    shifts = [v for k, v in changed.items() if k.startswith("test/plan_shift/") and not math.isnan(v)]
    assert shifts and all(v == 0.0 for v in shifts)
    assert changed["test/rmse_5s"] == recorded["test/rmse_5s"]
    assert "test/plan_shift/side/longitudinal_5s" not in recorded


def test_the_test_loader_shows_the_plan_of_the_run_and_keeps_the_recorded_one(shared_cache_dir) -> None:
    """`plan=brake` is the datamodule's test_plan: its test batches show the braking plan, with the
    recorded plan beside it (WhatIfBatch); validation batches and plan=recorded keep the recorded one."""
    from epn_lightning.data.datamodule import HighDDataModule

    braking = HighDDataModule(cache_dir=str(shared_cache_dir), limit_samples=64, test_plan="brake")
    braking.setup()
    recorded = HighDDataModule(cache_dir=str(shared_cache_dir), limit_samples=64)
    recorded.setup()
    shown = next(iter(braking.test_dataloader()))
    plain = next(iter(recorded.test_dataloader()))
    assert not isinstance(plain, WhatIfBatch) and not isinstance(
        next(iter(braking.val_dataloader())), WhatIfBatch
    )
    torch.testing.assert_close(shown.recorded_plan, plain.plan, rtol=0, atol=0)
    torch.testing.assert_close(shown.recorded().plan, plain.plan, rtol=0, atol=0)
    torch.testing.assert_close(shown.plan, apply_plan(plain, "brake", 5.0).plan, rtol=0, atol=0)
    assert not torch.equal(shown.plan, plain.plan)
    with pytest.raises(ConfigValueError, match="plan: expected an ego plan of the test pass"):
        HighDDataModule(cache_dir=str(shared_cache_dir), test_plan="stop")


def test_the_follower_example_is_drawn_under_both_plans() -> None:
    """The figure examples add the first follower, predicted under the recorded and the braking plan."""
    from epn_lightning.testpass import FigureExamples

    batch = straight_ego(synthetic_batch(2, 1), x=0.0)  # straight ahead of the follower
    k = torch.arange(-14, 1, dtype=torch.float32)
    batch.hist = torch.stack([torch.zeros(15), 4.0 * k], -1).expand(2, 15, 2).clone()
    batch.relation = torch.tensor([SIDE, FOLLOWER])
    batch.lat_label = torch.tensor([0, 0])
    collector = FigureExamples()
    collector.collect(TrajectoryModule("plan_following"), batch)
    examples = collector.examples
    assert [e.title for e in examples] == ["lane keep", "follower: recorded and braking plan"]
    follower = examples[1]
    assert follower.alt_preds.shape == follower.preds.shape == (1, 25, 2)
    assert follower.alt_preds[0, -1, 1] < follower.preds[0, -1, 1] - 10.0
    assert follower.alt_plan[-1, 1] < follower.plan[-1, 1]


def test_accelerating_plan_by_hand() -> None:
    """From (1, 2) at 10 m/s, +1.5 m/s^2 along +y: 12.75 m after 1 s, 70.75 m after 5 s."""
    plan = accelerating_plan(torch.tensor([[1.0, 2.0]]), torch.tensor([10.0]), 25, 5.0)
    assert plan.shape == (1, 25, 2) and torch.all(plan[0, :, 0] == 1.0)
    assert float(plan[0, 4, 1]) == pytest.approx(2.0 + 10.0 + 0.75)
    assert float(plan[0, 24, 1]) == pytest.approx(2.0 + 50.0 + 18.75)


def test_lane_change_profile_and_plans_by_hand() -> None:
    """q(1/4) = 10/64 - 15/256 + 6/1024; half the lane at 2 s, all of it from 4 s; constant speed."""
    q = lane_change_profile(torch.tensor([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0]))
    torch.testing.assert_close(q, torch.tensor([0.0, 0.0, 10 / 64 - 15 / 256 + 6 / 1024, 0.5, 1.0, 1.0]))
    position, speed = torch.tensor([[0.0, 0.0]]), torch.tensor([20.0])
    left = lane_change_plan(position, speed, 25, 5.0, -1)
    right = lane_change_plan(position, speed, 25, 5.0, +1, lane_width=3.75)
    assert float(left[0, 9, 0]) == pytest.approx(-LANE_WIDTH_M / 2) and float(left[0, 9, 1]) == pytest.approx(
        40.0
    )
    assert float(left[0, 4, 0]) == pytest.approx(-LANE_WIDTH_M * float(q[2]))
    assert float(left[0, 19, 0]) == pytest.approx(-LANE_WIDTH_M) and float(left[0, 24, 0]) == pytest.approx(
        -LANE_WIDTH_M
    )
    assert float(right[0, 24, 0]) == pytest.approx(3.75) and float(right[0, 24, 1]) == pytest.approx(100.0)
    with pytest.raises(ValueError, match="direction must be"):
        lane_change_plan(position, speed, 25, 5.0, 0)


def test_make_plan_rules_and_errors() -> None:
    ego_hist = torch.stack([torch.full((15,), 3.0), 20.0 + 4.0 * torch.arange(-14, 1.0)], -1).unsqueeze(0)
    speed = torch.tensor([20.0])
    brake = make_plan("brake", ego_hist, speed, 25, 5.0)  # no recorded future: straight along +y
    assert brake[0, 4].tolist() == pytest.approx([3.0, 20.0 + 20.0 - 1.5])
    assert float(brake[0, 24, 1]) == pytest.approx(20.0 + 20.0 * 5.0 - 1.5 * 25.0)  # still moving at 5 s
    accelerate = make_plan("accelerate", ego_hist, speed, 25, 5.0)
    torch.testing.assert_close(accelerate, accelerating_plan(ego_hist[:, -1], speed, 25, 5.0))
    with pytest.raises(ValueError, match="recorded future"):
        make_plan("recorded", ego_hist, speed, 25, 5.0)
    with pytest.raises(ValueError, match="unknown plan 'zigzag'"):
        make_plan("zigzag", ego_hist, speed, 25, 5.0)


def test_apply_plan_new_rules_use_the_batch_ego() -> None:
    batch = straight_ego(synthetic_batch(3, 4, seed=0))
    left = apply_plan(batch, "left", 5.0)
    torch.testing.assert_close(
        left.plan, lane_change_plan(batch.ego_hist[:, -1], batch.ego_speed, 25, 5.0, -1)
    )
    assert left.hist is batch.hist


def test_plans_csv_round_trip_and_errors(tmp_path) -> None:
    plans = {"slow": np.arange(50.0).reshape(25, 2) * 0.5, "my plan": np.ones((25, 2)) * [1.25, -3.5]}
    path = write_plans_csv(tmp_path / "plans.csv", plans)
    back = read_plans_csv(path, 25)
    assert list(back) == ["slow", "my plan"]
    for name, plan in plans.items():
        np.testing.assert_allclose(back[name], plan, atol=1e-6)
    table = pd.read_csv(path)
    assert list(table.columns) == ["plan", "step", "x_m", "y_m"] and table["step"].tolist()[:3] == [1, 2, 3]
    shuffled = table.sample(frac=1.0, random_state=0)  # rows in any order
    shuffled.to_csv(tmp_path / "shuffled.csv", index=False)
    np.testing.assert_allclose(
        read_plans_csv(tmp_path / "shuffled.csv", 25)["slow"], plans["slow"], atol=1e-6
    )
    table.drop(columns="y_m").to_csv(tmp_path / "a.csv", index=False)
    with pytest.raises(DataFormatError, match=r"a.csv, line 1, column y_m: expected a column named 'y_m'"):
        read_plans_csv(tmp_path / "a.csv", 25)
    bad = table.astype({"x_m": object})
    bad.loc[3, "x_m"] = "abc"
    bad.to_csv(tmp_path / "b.csv", index=False)
    with pytest.raises(
        DataFormatError, match=r"b.csv, line 5, column x_m: expected a number finite in float32"
    ):
        read_plans_csv(tmp_path / "b.csv", 25)
    table.drop(index=7).to_csv(tmp_path / "c.csv", index=False)
    with pytest.raises(
        DataFormatError,
        match=r"c.csv: expected each step 1..25 exactly once in plan 'slow' \(T_f = 25\), found '24 rows",
    ):
        read_plans_csv(tmp_path / "c.csv", 25)
    with pytest.raises(InputFileError, match="none.csv: expected a plans CSV file"):
        read_plans_csv(tmp_path / "none.csv", 25)


def test_who_can_react_to_a_plan_by_hand() -> None:
    """Target-relative: the ego ahead of the target and the plan passing within the gate of its
    lateral position reacts; the ego behind, or a plan that stays in another lane, does not."""
    tf = 4
    ys = torch.arange(1, tf + 1, dtype=torch.float64)
    ego_hist = torch.tensor(
        [
            [[0.0, 9.0], [0.0, 10.0]],
            [[0.0, -11.0], [0.0, -10.0]],
            [[3.7, 9.0], [3.7, 10.0]],
            [[3.7, 9.0], [3.7, 10.0]],
        ]
    )  # (4, 2, 2): ahead in lane, behind in lane, ahead one lane aside (twice)
    stay = torch.stack([torch.zeros(tf), 10.0 + ys], dim=-1)  # in the target's lane
    behind = torch.stack([torch.zeros(tf), -10.0 + ys], dim=-1)
    aside = torch.stack([torch.full((tf,), 3.7), 10.0 + ys], dim=-1)  # stays one lane over
    merge = torch.stack([torch.tensor([3.7, 2.5, 1.5, 0.2]), 10.0 + ys], dim=-1)  # moves in ahead
    plan = torch.stack([stay, behind, aside, merge]).float()  # (4, Tf, 2)
    assert REACTION_GATE_M == pytest.approx(LANE_WIDTH_M / 2)
    assert reacts_to_plan(plan, ego_hist, REACTION_GATE_M).tolist() == [True, False, False, True]


def test_a_causal_plan_is_the_constant_velocity_extrapolation_for_those_that_cannot_react() -> None:
    ego_hist = torch.tensor([[[0.0, 9.0], [0.0, 10.0]], [[0.0, -11.0], [0.0, -10.0]]])  # (2, 2, 2)
    braking = torch.tensor([[[0.0, 10.8], [0.0, 11.4], [0.0, 11.8]], [[0.0, -9.2], [0.0, -8.6], [0.0, -8.2]]])
    seen = causal_plan(braking, ego_hist, REACTION_GATE_M)  # (2, 3, 2)
    torch.testing.assert_close(seen[0], braking[0])  # the ego ahead: the follower sees the plan
    expected = torch.tensor([[0.0, -9.0], [0.0, -8.0], [0.0, -7.0]])  # x_t + tau (x_t - x_{t-1})
    torch.testing.assert_close(seen[1], expected)  # the ego behind: its constant velocity only
