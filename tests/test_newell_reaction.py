"""model.net.plan_gain_signal=newell: Newell's reaction to the plan, by hand, in the gain and
in time order."""

import pytest
import torch

from epn_lightning.analysis.plan_sensitivity import predict_under_plans
from epn_lightning.analysis.time_causality import dependence
from epn_lightning.errors import ConfigValueError
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.plan.causal import REACTION_GATE_M
from epn_lightning.models.plan.newell import newell_reaction
from epn_lightning.testing import synthetic_batch
from tests.net_settings import LEARNT_GAIN

TH, TF, DELAY, SPACING = 16, 25, 5, 7.5
K = torch.arange(1 - TH, 1, dtype=torch.float32)  # (Th,) history steps t-15 .. t
H = torch.arange(1, TF + 1, dtype=torch.float32)  # (Tf,) future steps 1 .. 25


def ego(gap: float, lateral: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """An ego `gap` m ahead of the target at t (negative: behind), `lateral` m aside, at 10 m/s
    (2 m per step): its history (1, Th, 2) and a plan (1, Tf, 2) at half that speed from step 1."""
    hist = torch.stack([torch.full((TH,), lateral), gap + 2.0 * K], dim=-1).unsqueeze(0)
    plan = torch.stack([torch.full((TF,), lateral), gap + 1.0 * H], dim=-1).unsqueeze(0)
    return hist, plan


def reaction(hist: torch.Tensor, plan: torch.Tensor) -> torch.Tensor:
    """newell_reaction for a target at 10 m/s (free path 2 m per step), (Tf,)."""
    free = (2.0 * H).unsqueeze(0)  # (1, Tf)
    cv = constant_velocity(hist, TF)
    return newell_reaction(plan, cv, hist, free, REACTION_GATE_M, DELAY, SPACING)[0]


def test_a_follower_held_by_the_ego_repeats_its_deviation_a_delay_later() -> None:
    """8 m behind at the same speed, the target is held under both paths: the constrained
    position is ego(h - 5) - 7.5 in both, so the reaction is the ego's lost metres 5 steps
    later: 0 to step 5, then -(h - 5)."""
    torch.testing.assert_close(reaction(*ego(8.0)), -(H - DELAY).clamp(min=0))


def test_a_follower_behind_a_long_gap_reacts_only_once_the_slower_ego_reaches_it() -> None:
    """30 m behind: the ego's half-speed path delayed by 5 steps less 7.5 m, 30 + (h - 5) - 7.5,
    falls below the target's 2h from h = 18 on; under the ego's constant velocity it never does.
    60 m behind, it never does within 5 s: no reaction at all."""
    expected = (17.5 - H).clamp(max=0.0)  # 0 to step 17, -0.5 at step 18, -7.5 at step 25
    torch.testing.assert_close(reaction(*ego(30.0)), expected)
    assert torch.equal(reaction(*ego(60.0)), torch.zeros(TF))


def test_a_leader_and_a_target_a_lane_aside_do_not_react() -> None:
    assert torch.equal(reaction(*ego(-20.0)), torch.zeros(TF))  # the ego behind: a leader
    assert torch.equal(reaction(*ego(8.0, lateral=3.7)), torch.zeros(TF))  # a lane aside


def test_a_close_cut_in_slows_the_target_from_the_lane_entry_plus_the_delay() -> None:
    """The ego 10 m ahead a lane aside (4.5 m) enters the target's lane at step 3 at half speed:
    from step 3 + 5 on the target is held at ego(h - 5) - 7.5 = 10 + (h - 5) - 7.5, against its
    free 2h under the ego's constant velocity (which stays a lane aside): -h - 2.5."""
    hist, plan = ego(10.0, lateral=4.5)
    plan[0, 2:, 0] = 0.0
    expected = torch.where(H >= 8, -H - 2.5, torch.zeros(TF))
    torch.testing.assert_close(reaction(hist, plan), expected)


def test_a_target_that_passes_the_ego_before_the_ego_enters_its_lane_is_not_held() -> None:
    """The ego 2 m ahead a lane aside at half the target's speed enters the target's lane at
    step 3: by then (and at every later step less the delay) the target at 10 m/s is ahead of it,
    so nothing holds it; the same ego 20 m ahead is still ahead when it enters: held from step
    3 + 5 at 20 + (h - 5) - 7.5 against its free 2h once that is lower, from step 8 on."""
    hist, plan = ego(2.0, lateral=3.7)
    plan[0, 2:, 0] = 0.0
    assert torch.equal(reaction(hist, plan), torch.zeros(TF))
    hist, plan = ego(20.0, lateral=3.7)
    plan[0, 2:, 0] = 0.0
    expected = torch.where(H >= 8, (7.5 - H).clamp(max=0.0), torch.zeros(TF))
    torch.testing.assert_close(reaction(hist, plan), expected)


def straight(batch, gaps: list[float]):
    """Targets at 10 m/s along +y in their lanes; each ego `gaps` m ahead in the same lane at
    10 m/s, its plan at that speed (the recorded plan of `dependence`)."""
    b = batch.batch_size
    gap = torch.tensor(gaps).view(b, 1)
    th = batch.hist.shape[1]
    k = torch.arange(1 - th, 1, dtype=torch.float32).expand(b, th)
    batch.hist = torch.stack([torch.zeros(b, th), 2.0 * k], dim=-1)  # (B, Th, 2)
    batch.ego_hist = torch.stack([torch.zeros(b, th), gap + 2.0 * k], dim=-1)
    batch.plan = torch.stack([torch.zeros(b, TF), gap + 2.0 * H.expand(b, TF)], dim=-1)
    batch.ego_speed = torch.full((b,), 10.0)
    return batch


def test_under_time_causal_the_gain_scales_newells_reaction_and_stays_causal_in_time() -> None:
    """time_causal with the Newell signal and the gain set to 0.5 at every step: under the
    half-speed plan the close follower (8 m) moves by 0.5 x its hand reaction, the one 60 m
    behind not at all; braking the plan after step h moves nothing before h + 5 steps."""
    batch = straight(synthetic_batch(2, 3, seed=6), [8.0, 60.0])
    torch.manual_seed(0)
    net = {
        **LEARNT_GAIN,
        "plan_conditioning": "time_causal",
        "plan_gain_signal": "newell",
        "reaction_model": "newell",
    }
    module = TrajectoryModule("epn", net=net).eval()
    gain = module.network.plan.gain
    assert gain.newell and not gain.instant and gain.gains[-1].out_features == TF
    torch.nn.init.constant_(gain.gains[-1].bias, 0.5)
    slow = batch.plan.clone()
    slow[..., 1] = torch.tensor([8.0, 60.0]).view(2, 1) + H
    kept, slowed = predict_under_plans(module, batch, [batch.plan, slow], seed=0)  # (B, K, Tf, 2)
    shift = (slowed - kept)[..., 1]  # (B, K, Tf)
    held = 0.5 * -(H - DELAY).clamp(min=0)  # (Tf,)
    torch.testing.assert_close(shift[0], held.expand_as(shift[0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(shift[1], torch.zeros_like(shift[1]), atol=1e-5, rtol=0)
    for steps in (3, 6, 12):
        out = dependence(module, batch, steps, delay_steps=DELAY, rate_hz=5.0, seed=0)
        assert torch.equal(out["before"], torch.zeros(2))
        assert out["after"][0] < -1.0


def test_the_signal_is_a_checked_choice_and_older_checkpoints_read_the_deviation() -> None:
    from epn_lightning.checkpoints import NET_SETTINGS_ADDED

    assert NET_SETTINGS_ADDED["plan_gain_signal"] == "deviation"
    with pytest.raises(ConfigValueError, match=r"model\.net\.plan_gain_signal.*deviation.*newell"):
        TrajectoryModule("epn", net={**LEARNT_GAIN, "plan_gain_signal": "idm"})
    with pytest.raises(ConfigValueError, match=r"model\.net\.newell_spacing_m.*> 0"):
        TrajectoryModule("epn", net={**LEARNT_GAIN, "plan_gain_signal": "newell", "newell_spacing_m": 0.0})
    plain = TrajectoryModule("epn", net=LEARNT_GAIN)  # the earlier default's gain reads both, Krauss's
    assert plain.net_config.plan_gain_signal == "both" and plain.network.plan.gain.newell
    assert plain.network.plan.krauss is not None and NET_SETTINGS_ADDED["reaction_model"] == "newell"


def test_both_signals_are_two_gains_on_the_delayed_deviation_and_newells_reaction() -> None:
    """signal=both, time-causal (no g0): gains [g1, gN] per step. A plan y = 10 + 2j - 0.1 j^2
    deviates from the speed of its first step by d(j) = -0.1 j (j - 1); with g1 = 0.5 on
    d(j - 5) and gN = 0.25 on a reaction of -1 at every step, the addition is
    -0.05 (j - 5)(j - 6) - 0.25 from step 5 and -0.25 before; Newell's reaction is required."""
    from epn_lightning.models.plan.gain import PlanGain

    gain = PlanGain(
        enc_size=3, future_steps=TF, delay_steps=DELAY, hidden=4, slope=0.1, instant=False, signal="both"
    )
    assert gain.delayed_deviation and gain.newell and gain.gains[-1].out_features == 2 * TF
    with torch.no_grad():
        gain.gains[-1].bias[:TF] = 0.5
        gain.gains[-1].bias[TF:] = 0.25
    j = torch.arange(TF, dtype=torch.float32)  # the plan's own steps 0 .. 24
    plan = torch.stack([torch.zeros(TF), 10.0 + 2.0 * j - 0.1 * j.square()], dim=-1).unsqueeze(0)
    added = gain(torch.randn(1, 3), plan, reaction=-torch.ones(1, TF))[0, 0]  # (Tf, 2)
    expected = torch.where(j >= DELAY, -0.05 * (j - DELAY) * (j - DELAY - 1), torch.zeros(TF)) - 0.25
    torch.testing.assert_close(added[:, 1], expected)
    assert torch.equal(added[:, 0], torch.zeros(TF))
    with pytest.raises(ValueError, match="Newell's reaction is required exactly when the gain reads it"):
        gain(torch.randn(1, 3), plan)


def test_a_fixed_newell_reaction_moves_an_untrained_model_by_the_hand_reaction_in_time_order() -> None:
    """`newell_reaction_fixed`: Newell's reaction enters the prior at gain 1, outside the learnt
    gain (zero at the start): under the half-speed plan the close follower moves by exactly
    -(h - 5), the one 60 m behind not at all, and nothing moves before h + 5 steps."""
    batch = straight(synthetic_batch(2, 3, seed=6), [8.0, 60.0])
    torch.manual_seed(0)
    net = {
        **LEARNT_GAIN,
        "plan_conditioning": "time_causal",
        "newell_reaction_fixed": True,
        "plan_gain_signal": "deviation",
        "reaction_model": "newell",
    }
    module = TrajectoryModule("epn", net=net).eval()
    assert module.network.plan.fixed_newell and not module.network.plan.gain.newell
    slow = batch.plan.clone()
    slow[..., 1] = torch.tensor([8.0, 60.0]).view(2, 1) + H
    kept, slowed = predict_under_plans(module, batch, [batch.plan, slow], seed=0)  # (B, K, Tf, 2)
    shift = (slowed - kept)[..., 1]  # (B, K, Tf)
    torch.testing.assert_close(shift[0], (-(H - DELAY).clamp(min=0)).expand_as(shift[0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(shift[1], torch.zeros_like(shift[1]), atol=1e-5, rtol=0)
    for steps in (3, 6, 12):
        assert torch.equal(dependence(module, batch, steps, DELAY, 5.0, 0)["before"], torch.zeros(2))
    without_plan = TrajectoryModule("epn_no_plan", net={"newell_reaction_fixed": True})
    assert without_plan.network.plan is None or not without_plan.network.plan.fixed_newell
