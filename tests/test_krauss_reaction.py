"""model.net.reaction_model=krauss: Krauss's safe-speed reaction to the plan, by hand, in any
units, in time order, and in the model."""

import pytest
import torch

from epn_lightning.analysis.plan_sensitivity import predict_under_plans
from epn_lightning.analysis.time_causality import dependence
from epn_lightning.errors import ConfigValueError
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.plan.causal import REACTION_GATE_M
from epn_lightning.models.plan.krauss import KraussParams, krauss_position, krauss_reaction
from epn_lightning.testing import synthetic_batch
from tests.net_settings import LEARNT_GAIN

TH, TF = 15, 25
K = torch.arange(1 - TH, 1, dtype=torch.float32)  # (Th,) history steps t-14 .. t
H = torch.arange(1, TF + 1, dtype=torch.float32)  # (Tf,) future steps 1 .. 25
SUMO = KraussParams(
    tau_s=1.0,
    decel_mps2=4.5,
    accel_mps2=2.6,
    emergency_mps2=9.0,
    spacing_m=7.5,
    headroom_mps=0.0,
    step_s=0.2,
    metres_per_unit=1.0,
)


def ego(gap: float, first_step_m: float, lateral: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """An ego `gap` m ahead of the target at t, `lateral` m aside, at 10 m/s (2 m per step): its
    history (1, Th, 2) and a plan (1, Tf, 2) that covers `first_step_m` in its first step and
    stands still after it."""
    hist = torch.stack([torch.full((TH,), lateral), gap + 2.0 * K], dim=-1).unsqueeze(0)
    plan = torch.stack([torch.full((TF,), lateral), torch.full((TF,), gap + first_step_m)], dim=-1)
    return hist, plan.unsqueeze(0)


def reaction(
    hist: torch.Tensor, plan: torch.Tensor, params: KraussParams = SUMO, unit: float = 1.0
) -> torch.Tensor:
    """krauss_reaction for a target at 10 m/s (free path 2 m per step), positions in `unit` m, (Tf,)."""
    free = (2.0 * H).unsqueeze(0) / unit  # (1, Tf)
    hist, plan = hist / unit, plan / unit
    cv = constant_velocity(hist, TF)
    params = KraussParams(**{**params.__dict__, "metres_per_unit": unit})
    return krauss_reaction(plan, cv, hist, free, REACTION_GATE_M / unit, params)[0]


def test_the_first_two_steps_by_hand() -> None:
    """20 m behind the ego, both at 10 m/s: at step 1 the follower reads the ego at t, as under
    constant velocity, so nothing moves. At step 2 it reads the ego after a 1 m first step (5 m/s,
    21 m ahead of the target's origin): gap 21 - 2 - 7.5 = 11.5, safe speed
    5 + (11.5 - 5) / ((5 + 10) / 9 + 1) = 7.4375 m/s, below what braking at 9 m/s^2 allows
    (10 - 1.8 = 8.2 m/s), so it drives 8.2 m/s against 10 (its gap at 10 m/s would be 12.5 m,
    the safe speed 10.78 m/s, above its free 10): -0.36 m."""
    shift = reaction(*ego(20.0, 1.0))
    assert shift[0] == 0
    torch.testing.assert_close(shift[1], torch.tensor(-0.36), atol=1e-5, rtol=0)


def test_a_softer_emergency_bound_by_hand() -> None:
    """With an emergency braking of 20 m/s^2 the safe speed 7.4375 m/s is what it drives at step
    2: (7.4375 - 10) * 0.2 = -0.5125 m."""
    params = KraussParams(**{**SUMO.__dict__, "emergency_mps2": 20.0})
    torch.testing.assert_close(reaction(*ego(20.0, 1.0), params)[1], torch.tensor(-0.5125), atol=1e-5, rtol=0)


def test_a_stopping_ego_stops_its_follower_behind_it_and_the_units_do_not_matter() -> None:
    """The ego stops 21 m ahead: the follower, free at 10 m/s under constant velocity, falls
    back step by step and stands at 5 s behind the ego's standstill position less the spacing,
    not further than braking from 10 m/s allows. In units of 10 m the shift is the same,
    divided by 10."""
    shift = reaction(*ego(20.0, 1.0))
    assert (shift <= 1e-6).all() and (shift[1:].diff() <= 1e-5).all()  # it falls back, monotonically
    end = 2.0 * TF + shift[-1]  # where it stands at 5 s
    assert 12.0 < end <= 21.0 - 7.5 + 1e-4
    torch.testing.assert_close(reaction(*ego(20.0, 1.0), unit=10.0), shift / 10.0, atol=1e-5, rtol=1e-5)


def test_a_leader_a_target_a_lane_aside_and_one_behind_a_long_gap_do_not_react() -> None:
    assert torch.equal(reaction(*ego(-20.0, 1.0)), torch.zeros(TF))  # the ego behind: a leader
    assert torch.equal(reaction(*ego(20.0, 1.0, lateral=3.7)), torch.zeros(TF))  # a lane aside
    fast = ego(200.0, 2.4)[0], ego(200.0, 2.4)[1] + 2.4 * (H - 1).view(1, TF, 1) * torch.tensor([0.0, 1.0])
    assert torch.equal(reaction(*fast), torch.zeros(TF))  # far ahead and faster: free under both


def test_headroom_adds_speed_to_the_free_path_by_hand() -> None:
    """A target the ego does not hold (a lane aside) drives its free path plus the headroom:
    1.5 m/s more, reached at 2.6 m/s^2, adds 0.52, 1.04, then 1.5 m/s, i.e. 0.104, 0.312, 0.612,
    0.912 m by steps 1 to 4, and 0.3 m per step after. Held behind a stopping ego 20 m ahead, the
    follower with headroom would have closed in under constant velocity, so it falls back further."""
    hist, plan = ego(20.0, 1.0, lateral=3.7)
    free = (2.0 * H).unsqueeze(0)  # (1, Tf) 10 m/s
    params = KraussParams(**{**SUMO.__dict__, "headroom_mps": 1.5})
    aside = krauss_position(
        torch.cat([hist, plan], dim=1), free, torch.tensor([True]), REACTION_GATE_M, params
    )
    added = torch.tensor([0.104, 0.312, 0.612, 0.912, 1.212])
    torch.testing.assert_close(aside[0, :5] - free[0, :5], added, atol=1e-5, rtol=0)
    torch.testing.assert_close(
        aside[0, -1] - free[0, -1], torch.tensor(0.612 + 0.3 * (TF - 3)), atol=1e-4, rtol=0
    )
    assert reaction(*ego(20.0, 1.0), params)[-1] < reaction(*ego(20.0, 1.0))[-1] - 1.0


def test_the_reaction_reads_the_plan_up_to_the_step_before() -> None:
    """Changing the plan from step h + 1 on changes nothing at steps 1 .. h + 1."""
    hist, plan = ego(15.0, 2.0)
    kept = plan.clone()
    kept[..., 1] = 15.0 + 2.0 * H  # the ego keeps its speed
    for h in (2, 7, 14):
        changed = kept.clone()
        changed[:, h:, 1] = changed[:, h - 1 : h, 1]  # stands still from step h + 1
        before = reaction(hist, kept)[: h + 1]
        assert torch.equal(reaction(hist, changed)[: h + 1], before)
        assert reaction(hist, changed)[h + 2 :].min() < -0.1


def model_batch(gap: float):
    """Two targets at 10 m/s, the ego `gap` m ahead at 10 m/s in the first's lane and 3.7 m
    aside of the second; the batch's plan keeps the ego's speed."""
    batch = synthetic_batch(2, 3, seed=6)
    hist, _ = ego(gap, 2.0)
    lateral = torch.tensor([0.0, 3.7]).view(2, 1, 1) * torch.tensor([1.0, 0.0])
    batch.hist = torch.stack([torch.zeros(TH), 2.0 * K], dim=-1).expand(2, -1, -1).clone()
    batch.ego_hist = hist.expand(2, -1, -1) + lateral
    batch.plan = constant_velocity(batch.ego_hist, TF)  # (B, Tf, 2)
    batch.ego_speed = torch.full((2,), 10.0)
    return batch, lateral


def assert_causal_at_one_step(module: TrajectoryModule) -> None:
    """The follower 17.5 m behind the ego of `model_batch` (the gap its headway asks for): braking
    the plan after step h moves nothing at steps 1 .. h + 1, and the follower at h + 2; the target
    a lane aside never moves."""
    close, _ = model_batch(17.5)
    for steps in (3, 6, 12):
        assert torch.equal(dependence(module, close, steps, 1, 5.0, 0)["before"], torch.zeros(2))
        moved = dependence(module, close, steps, 2, 5.0, 0)["before"]
        assert moved[0] > 0 and moved[1] == 0


def test_krauss_in_the_model_is_time_causal_with_one_step_and_moves_by_the_hand_reaction() -> None:
    """time_causal with the fixed reaction under reaction_model=krauss: an untrained model (the
    learnt gain zero) moves the follower 20 m behind the stopping ego by exactly Krauss's
    reaction on its lane-keeping path (10 m/s), the target a lane aside not at all. 17.5 m
    behind (the gap its headway asks for), braking the plan after step h moves nothing at steps
    1 .. h + 1, and the follower at h + 2."""
    torch.manual_seed(0)
    net = {
        **LEARNT_GAIN,
        "plan_conditioning": "time_causal",
        "newell_reaction_fixed": True,
        "reaction_model": "krauss",
    }
    module = TrajectoryModule("epn", net=net).eval()
    assert module.network.plan.krauss == KraussParams(**{**SUMO.__dict__, "metres_per_unit": 10.0})
    batch, lateral = model_batch(20.0)
    stopping = ego(20.0, 1.0)[1].expand(2, -1, -1) + lateral
    kept, stopped = predict_under_plans(module, batch, [batch.plan, stopping], seed=0)  # (B, K, Tf, 2)
    shift = (stopped - kept)[..., 1]  # (B, K, Tf)
    torch.testing.assert_close(shift[0], reaction(*ego(20.0, 1.0)).expand_as(shift[0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(shift[1], torch.zeros_like(shift[1]), atol=1e-5, rtol=0)
    assert_causal_at_one_step(module)


def test_krauss_settings_are_checked() -> None:
    with pytest.raises(ConfigValueError, match=r"model\.net\.krauss_tau_s.*> 0"):
        TrajectoryModule("epn", net={"krauss_tau_s": 0.0})
    with pytest.raises(ConfigValueError, match=r"model\.net\.krauss_headroom_mps.*>= 0"):
        TrajectoryModule("epn", net={"krauss_headroom_mps": -1.0})
    with pytest.raises(ConfigValueError, match=r"model\.net\.reaction_model.*newell.*krauss"):
        TrajectoryModule("epn", net={"reaction_model": "idm"})
    with pytest.raises(ValueError, match="at least 2 history steps"):
        krauss_reaction(
            torch.zeros(1, TF, 2), torch.zeros(1, TF, 2), torch.ones(1, 1, 2), torch.zeros(1, TF), 1.0, SUMO
        )
