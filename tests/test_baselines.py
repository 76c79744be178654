"""Lane keeping and plan following (IDM) baselines, against values computed by hand."""

import math

import pytest
import torch

from epn_lightning.data.relations import FOLLOWER, SIDE
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.baselines import IDMConfig, idm_rollout, least_squares_step
from epn_lightning.testing import synthetic_batch

DT = 0.2


def one_lane_batch(b: int = 2):
    """Targets at 10 m/s (2 m per step), 0.3 m to the right of where they were 5 steps before."""
    batch = synthetic_batch(b, 2, seed=0)
    k = torch.arange(-14, 1, dtype=torch.float32)  # (Th,)
    batch.hist = torch.stack([-0.06 * k, 2.0 * k], dim=-1).expand(b, 15, 2).clone()  # x drifts 0.06 m/step
    batch.hist[:, -5, 1] += 0.5  # y at t-0.8 s
    batch.hist[:, -2, 1] -= 0.5  # y at t-0.2 s
    return batch


def test_least_squares_step_by_hand() -> None:
    """Last 6 y positions -10, -8+0.5, -6, -4, -2-0.5, 0 at centred times -2.5..2.5 (sum tau^2 = 17.5):
    slope 2 + (0.5 * -1.5 - 0.5 * 1.5) / 17.5 = 2 - 3/35 m per step."""
    step = least_squares_step(one_lane_batch().hist, 6)
    assert float(step[0, 1]) == pytest.approx(2.0 - 3 / 35, rel=1e-6)
    assert float(step[0, 0]) == pytest.approx(-0.06, rel=1e-5)


def test_lane_keeping_holds_the_lateral_position() -> None:
    batch = one_lane_batch()
    model = TrajectoryModule("lane_keeping").eval()
    pred, probs = model(batch)
    assert pred.shape == (2, 1, 25, 2) and probs is None
    assert torch.all(pred[..., 0] == 0.0)  # x_t = 0 held; constant velocity would drift 1.5 m
    assert float(pred[0, 0, 4, 1]) == pytest.approx(5 * (2.0 - 3 / 35), rel=1e-6)
    assert not model.has_trainable_parameters


def test_idm_first_step_by_hand() -> None:
    """v = 10 m/s, leader 30 m ahead (gap 25 m) standing still. s* = 2 + 15 + 10*10/(2 sqrt(1.5))
    = 57.82 m; a = 1 - 1 - (57.82/25)^2 = -5.350 m/s^2; v' = 8.930; y' = (10 + 8.930)/2 * 0.2."""
    p = IDMConfig()
    lead = torch.full((1, 25), 30.0)
    y = idm_rollout(torch.zeros(1), torch.tensor([10.0]), torch.tensor([30.0]), lead, DT, p)
    wanted = 2.0 + 15.0 + 100.0 / (2 * math.sqrt(1.5))
    accel = -((wanted / 25.0) ** 2)
    v1 = 10.0 + accel * DT
    assert float(y[0, 0]) == pytest.approx((10.0 + v1) / 2 * DT, rel=1e-5)
    assert torch.all(y[0, 1:] >= y[0, :-1])  # never reverses
    assert float(y[0, -1]) < 30.0 - p.vehicle_length_m  # stops behind the leader


def test_idm_free_road_keeps_the_speed() -> None:
    """A leader 1 km ahead at the follower's speed: the interaction term is (s*/s)^2 ~ 2e-4,
    so the follower keeps ~10 m/s: y at 5 s ~ 50 m."""
    lead = 1000.0 + 2.0 * torch.arange(1, 26, dtype=torch.float32).view(1, 25)
    y = idm_rollout(torch.zeros(1), torch.tensor([10.0]), torch.tensor([1000.0]), lead, DT, IDMConfig())
    assert float(y[0, -1]) == pytest.approx(50.0, abs=0.05)


def test_plan_following_reacts_for_followers_only() -> None:
    """Both targets have the ego 30 m ahead, standing still; only sample 0 is a follower."""
    batch = one_lane_batch()
    batch.relation = torch.tensor([FOLLOWER, SIDE])
    batch.ego_hist = torch.zeros(2, 15, 2)
    batch.ego_hist[..., 1] = 30.0
    batch.plan = torch.zeros(2, 25, 2)
    batch.plan[..., 1] = 30.0
    following = TrajectoryModule("plan_following").eval()
    keeping = TrajectoryModule("lane_keeping").eval()
    pred, keep = following(batch)[0], keeping(batch)[0]
    assert torch.equal(pred[1], keep[1])  # not a follower: lane keeping
    assert torch.all(pred[0, 0, :, 0] == 0.0)
    assert float(pred[0, 0, -1, 1]) < 25.0 < float(keep[0, 0, -1, 1])  # stops behind the ego


def test_plan_following_settings_from_config() -> None:
    model = TrajectoryModule("plan_following", baseline={"fit_window_s": 0.4, "idm": {"min_gap_m": 3.0}})
    assert model.head.baseline.fit_points == 3 and model.head.baseline.idm.min_gap_m == 3.0
    with pytest.raises(TypeError):
        TrajectoryModule("plan_following", baseline={"idm": {"gap": 3.0}})


def test_plan_following_prior_is_the_rule_in_network_units() -> None:
    """net.residual_prior=plan_following with the rule's fit window (6 points = 1 s at 5 Hz):
    the prior of the scaled batch times 10 m is the plan_following rule's prediction; under
    another plan only the follower's prior changes."""
    batch = one_lane_batch()
    batch.relation = torch.tensor([FOLLOWER, SIDE])
    batch.ego_hist = torch.zeros(2, 15, 2)
    batch.ego_hist[..., 1] = 30.0
    batch.plan = torch.zeros(2, 25, 2)
    batch.plan[..., 1] = 30.0  # the ego stands 30 m ahead
    epn = TrajectoryModule("epn", net={"residual_prior": "plan_following", "residual_fit_steps": 6})
    assert epn.prior_reads_plan and not TrajectoryModule("epn").prior_reads_plan
    scaled = epn.scaled_batch(batch)
    prior = epn.trajectory_prior(scaled) * 10.0  # (2, 1, 25, 2) metres
    rule = TrajectoryModule("plan_following").eval()(batch)[0]
    torch.testing.assert_close(prior, rule, atol=1e-4, rtol=0)
    driving = scaled.plan + torch.tensor([0.0, 1.0]) * torch.arange(1, 26).view(1, 25, 1)  # 10 m per step
    moved = epn.trajectory_prior(scaled, driving) * 10.0
    assert torch.equal(moved[1], prior[1])  # the side target keeps its lane-keeping prior
    assert float(moved[0, 0, -1, 1]) > float(prior[0, 0, -1, 1]) + 10.0  # the follower no longer stops
