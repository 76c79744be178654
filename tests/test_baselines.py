"""Lane keeping and plan following (IDM) baselines, against values computed by hand."""

import math

import pytest
import torch

from epn_lightning.data.relations import FOLLOWER, SIDE
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.baselines import IDMConfig, idm_rollout
from epn_lightning.models.priors import least_squares_step, residual_prior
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
    assert not model.trainable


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
    assert model.network.head.baseline.fit_points == 3 and model.network.head.baseline.idm.min_gap_m == 3.0
    with pytest.raises(TypeError):
        TrajectoryModule("plan_following", baseline={"idm": {"gap": 3.0}})


def ego_stops_batch():
    """one_lane_batch with a follower (sample 0) and a side target (sample 1) of an ego that drove
    2 m per step up to t (y = 30 + 2 k, k <= 0) and then stands at y = 30."""
    batch = one_lane_batch()
    batch.relation = torch.tensor([FOLLOWER, SIDE])
    k = torch.arange(-14, 1, dtype=torch.float32)
    batch.ego_hist = torch.stack([torch.zeros(15), 30.0 + 2.0 * k], dim=-1).expand(2, 15, 2).clone()
    batch.plan = torch.zeros(2, 25, 2)
    batch.plan[..., 1] = 30.0
    return batch


def test_newell_prior_by_hand() -> None:
    """Delay 2 steps. The ego drove 2 m per step up to t (y = 30 + 2 k, k <= 0), then stands at
    y = 30. The follower (sample 0) repeats that 2 steps later: +2, +4, then +4 for ever; the
    side target (sample 1) keeps its lane-keeping prior. Lateral positions are held."""
    batch = ego_stops_batch()
    prior = residual_prior("newell", 25, 6, newell_delay_steps=2)
    assert prior.reads_plan
    out = prior(batch)  # (2, 1, 25, 2)
    expected = torch.full((25,), 4.0)
    expected[0] = 2.0
    torch.testing.assert_close(out[0, 0, :, 1], expected)
    keep = residual_prior("lane_keeping", 25, 6)(batch.hist)  # (2, 1, 25, 2)
    torch.testing.assert_close(out[1], keep[1])
    assert torch.all(out[..., 0] == batch.hist[:, -1:, 0].view(2, 1, 1))
    driving = 30.0 + 2.0 * torch.arange(1, 26, dtype=torch.float32)  # the ego keeps 2 m per step
    plan = torch.stack([torch.zeros(25), driving], dim=-1).expand(2, 25, 2)
    torch.testing.assert_close(prior(batch, plan)[0, 0, :, 1], 2.0 * torch.arange(1, 26, dtype=torch.float32))
    with pytest.raises(ValueError, match="needs more than 15 history steps"):
        residual_prior("newell", 25, 6, newell_delay_steps=15)(batch)


def test_newell_prior_in_the_module() -> None:
    """model.net.residual_prior=newell: the module's prior reads the plan; 1 s = 5 steps at 5 Hz;
    a negative delay is refused by key."""
    epn = TrajectoryModule("epn", net={"residual_prior": "newell"})
    assert epn.network.prior_reads_plan and epn.network.prior.delay == 5
    assert not TrajectoryModule("epn").network.prior_reads_plan
    with pytest.raises(ValueError, match="model.net.newell_delay_s"):
        TrajectoryModule("epn", net={"residual_prior": "newell", "newell_delay_s": -1.0})


def test_newell_following_rule_is_the_prior_in_metres() -> None:
    """model=newell_following: the newell prior with 6 fit points and 5 delay steps on the batch in metres."""
    batch = ego_stops_batch()
    rule = TrajectoryModule("newell_following").eval()
    pred, probs = rule(batch)
    assert probs is None and rule.protocol == "unimodal"
    torch.testing.assert_close(pred, residual_prior("newell", 25, 6, newell_delay_steps=5)(batch))
    assert float(pred[0, 0, -1, 1]) == pytest.approx(10.0)  # the ego's last 5 steps of 2 m, then standing


def test_damped_lateral_by_hand() -> None:
    """one_lane_batch drifts 0.06 m per step to the left (x falling). With a time constant of 2
    steps the lane-keeping prior moves 0.06 * 2 * (1 - e^(-h/2)) of it: 0.04722 m at h = 1,
    0.10373 at h = 4, and at most 0.12 m (2 steps of the drift); 0 is the lateral position held."""
    batch = one_lane_batch()
    damped = residual_prior("lane_keeping", 25, 6, lateral_decay_steps=2.0)(batch.hist)  # (2, 1, 25, 2)
    held = residual_prior("lane_keeping", 25, 6)(batch.hist)
    assert float(damped[0, 0, 0, 0]) == pytest.approx(-0.06 * 2 * (1 - math.exp(-0.5)), rel=1e-5)
    assert float(damped[0, 0, 3, 0]) == pytest.approx(-0.06 * 2 * (1 - math.exp(-2.0)), rel=1e-5)
    assert float(damped[0, 0, -1, 0]) == pytest.approx(-0.12, rel=1e-4)
    torch.testing.assert_close(damped[..., 1], held[..., 1])  # longitudinal unchanged
    assert torch.all(held[..., 0] == 0.0)


def test_lateral_decay_in_the_module_and_its_refusals() -> None:
    """model.net.lateral_decay_s is in seconds (1.6 s = 8 steps at 5 Hz) and reaches the newell
    prior too; a negative value is refused by key."""
    lk = TrajectoryModule("epn", net={"residual_prior": "lane_keeping", "lateral_decay_s": 1.6})
    assert lk.network.prior.lateral_decay_steps == pytest.approx(8.0)
    nw = TrajectoryModule("epn", net={"residual_prior": "newell", "lateral_decay_s": 1.6})
    assert nw.network.prior.lane_keeping.lateral_decay_steps == pytest.approx(8.0)
    with pytest.raises(ValueError, match="model.net.lateral_decay_s: expected a time constant"):
        TrajectoryModule("epn", net={"residual_prior": "lane_keeping", "lateral_decay_s": -1.0})
    assert TrajectoryModule("epn").network.prior.lateral_decay_steps == pytest.approx(
        6.0
    )  # the default, 1.2 s


def test_newell_lateral_gate_by_hand() -> None:
    """Gate 1.5: the follower (sample 0) with the ego 1.4 m to its side at t repeats the ego's
    motion (+4 m at 5 s); with the ego 1.6 m aside, on either side, it is passing, not following,
    and keeps lane keeping. The side target is not touched."""
    batch = ego_stops_batch()
    gated = residual_prior("newell", 25, 6, newell_delay_steps=2, follower_gate_lateral=1.5)
    keep = residual_prior("lane_keeping", 25, 6)(batch.hist)  # (2, 1, 25, 2)
    x_t = float(batch.hist[0, -1, 0])
    kept = float(keep[0, 0, -1, 1] - batch.hist[0, -1, 1])  # lane keeping's 5 s displacement
    for offset, follows in ((1.4, True), (-1.4, True), (1.6, False), (-1.6, False)):
        batch.ego_hist[0, :, 0] = x_t + offset
        out = gated(batch)  # (2, 1, 25, 2)
        end = float(out[0, 0, -1, 1] - batch.hist[0, -1, 1])
        assert end == pytest.approx(4.0 if follows else kept), offset
        torch.testing.assert_close(out[1], keep[1])
    with pytest.raises(ValueError, match="lateral gate must be > 0"):
        residual_prior("newell", 25, 6, follower_gate_lateral=0.0)


def test_newell_gate_in_metres_through_the_module() -> None:
    """model.net.follower_gate_lateral_m is in metres: the prior, which sees positions / position_scale_m,
    gets it scaled; the newell_following rule (in metres) gets it as it is; null turns it off;
    0 is refused by key."""
    epn = TrajectoryModule("epn", net={"residual_prior": "newell", "position_scale_m": 10.0})
    assert epn.network.prior.gate_lateral == pytest.approx(0.15)  # the default 1.5 m
    assert TrajectoryModule("newell_following").network.head.baseline.gate_lateral == pytest.approx(1.5)
    ungated = TrajectoryModule("epn", net={"residual_prior": "newell", "follower_gate_lateral_m": None})
    assert ungated.network.prior.gate_lateral is None
    with pytest.raises(ValueError, match="model.net.follower_gate_lateral_m: expected a lateral offset"):
        TrajectoryModule("epn", net={"residual_prior": "newell", "follower_gate_lateral_m": 0.0})


def test_plan_following_uses_the_same_gate() -> None:
    """The IDM rule: a follower 1.6 m beside the ego (the default gate 1.5 m) is lane keeping;
    0.5 m beside it, it stops behind the ego as before."""
    batch = ego_stops_batch()
    following = TrajectoryModule("plan_following").eval()
    assert following.network.head.baseline.gate_lateral == pytest.approx(1.5)
    keep = TrajectoryModule("lane_keeping").eval()(batch)[0]  # (2, 1, 25, 2)
    x_t = float(batch.hist[0, -1, 0])
    batch.ego_hist[0, :, 0] = x_t + 1.6
    torch.testing.assert_close(following(batch)[0][0], keep[0])
    batch.ego_hist[0, :, 0] = x_t + 0.5
    assert float(following(batch)[0][0, 0, -1, 1]) < float(keep[0, 0, -1, 1])
