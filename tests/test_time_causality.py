"""The temporal-independence test (analysis/time_causality.py): the changed plan by hand, a rule
that passes it exactly, the paper conditioning and causal conditioning that do not, the CLI."""

import json
from pathlib import Path

import pytest
import torch

from epn_lightning.analysis.time_causality import brake_after, dependence, main, summarise
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.relations import FOLLOWER
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.plan.causal import REACTION_GATE_M, reacts_to_plan
from epn_lightning.testing import synthetic_batch
from tests.net_settings import LEARNT_GAIN

RATE_HZ = 5.0


def straight_ahead(batch: TrajectoryBatch, lateral_m: list[float]) -> TrajectoryBatch:
    """Each ego 20 m ahead of its target at t and `lateral_m` to its side, driving along +y at
    10 m/s (2 m per 0.2 s step), history and plan."""
    b = batch.batch_size
    side = torch.tensor(lateral_m).view(b, 1)
    k, tau = torch.arange(-15, 1, dtype=torch.float32), torch.arange(1, 26, dtype=torch.float32)
    batch.ego_hist = torch.stack([side.expand(b, 16), 20.0 + 2.0 * k.expand(b, 16)], dim=-1)  # (B, Th, 2)
    batch.plan = torch.stack([side.expand(b, 25), 20.0 + 2.0 * tau.expand(b, 25)], dim=-1)  # (B, Tf, 2)
    batch.ego_speed = torch.full((b,), 10.0)
    return batch


def test_brake_after_keeps_the_plan_then_brakes_from_its_speed_by_hand() -> None:
    plan = torch.stack([torch.zeros(25), 2.0 * torch.arange(1, 26.0)], dim=-1).unsqueeze(0)  # 10 m/s
    ego_hist = torch.zeros(1, 16, 2)
    changed = brake_after(plan, ego_hist, 5, RATE_HZ)  # kept to step 5 (y = 10 m), then -3 m/s^2
    assert torch.equal(changed[:, :5], plan[:, :5])
    assert changed[0, 9, 1].item() == pytest.approx(10.0 + 10.0 - 1.5)  # 1 s later: v t - a t^2 / 2
    assert changed[0, 24, 1].item() == pytest.approx(10.0 + 100.0 / 6.0)  # stopped after 10/3 s
    assert torch.equal(changed[..., 0], plan[..., 0])  # along the planned path
    with pytest.raises(ValueError, match="steps kept must be in 1 .. 24"):
        brake_after(plan, ego_hist, 25, RATE_HZ)


def test_newell_following_is_time_causal_with_its_delay_and_epn_paper_is_not() -> None:
    """Newell's follower repeats the ego's plan 1 s (5 steps) later: kept for h steps, nothing
    moves before h + 5, while a braking plan moves the follower back by the end. The paper's
    conditioning reads the whole plan into enc: every target moves before h."""
    batch = straight_ahead(synthetic_batch(4, 3, seed=2), [0.0, 0.0, 0.5, -0.5])
    batch.relation = torch.full((4,), FOLLOWER)
    rule = TrajectoryModule("newell_following").eval()
    for steps in (5, 10, 15):
        out = dependence(rule, batch, steps, delay_steps=5, rate_hz=RATE_HZ, seed=0)
        assert torch.equal(out["before"], torch.zeros(4))
        assert (out["after"] < -1.0).all()  # the followers brake
        early = dependence(rule, batch, steps, delay_steps=6, rate_hz=RATE_HZ, seed=0)
        assert (early["before"] > 0).all()  # one step more and the reaction shows
    torch.manual_seed(0)
    paper = TrajectoryModule("epn_paper").eval()
    rows = summarise(paper, [batch], kept_s=[1.0, 3.0], delay_s=0.0, rate_hz=RATE_HZ)
    assert set(rows) == {"1", "3"} and all(row["targets"] == 4 for row in rows.values())
    # untrained, its answers move by millimetres, but they move: the plan after h reaches step 1
    assert all(row["before_max_m"] >= row["before_mean_m"] > 0 for row in rows.values())
    assert all(0.0 <= row["violating"] <= 1.0 for row in rows.values())


def test_causal_conditioning_moves_only_the_targets_that_can_react_and_them_before_h() -> None:
    """Targets 0, 1: the ego ahead in their lane (they react); 2, 3: the ego a lane aside (they
    see its constant-velocity extrapolation under both plans and do not move at all)."""
    lane = 2 * REACTION_GATE_M + 0.5
    batch = straight_ahead(synthetic_batch(4, 3, seed=3), [0.0, 0.3, lane, -lane])
    changed = brake_after(batch.plan, batch.ego_hist, 10, RATE_HZ)
    reacts = reacts_to_plan(batch.plan, batch.ego_hist, REACTION_GATE_M)
    assert reacts.tolist() == [True, True, False, False]
    assert torch.equal(reacts, reacts_to_plan(changed, batch.ego_hist, REACTION_GATE_M))
    torch.manual_seed(0)
    causal = TrajectoryModule("epn", net={**LEARNT_GAIN, "plan_conditioning": "causal"}).eval()
    assert causal.net_config.plan_conditioning == "causal"
    out = dependence(causal, batch, 10, delay_steps=0, rate_hz=RATE_HZ, seed=0)
    assert torch.equal(out["before"][2:], torch.zeros(2)) and torch.equal(out["after"][2:], torch.zeros(2))
    assert (out["before"][:2] > 0).all()  # not time-causal: they move before the plan changes


def test_the_command_prints_and_writes_the_rows(
    checkpoint: Path, shared_cache_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "tc"
    code = main(
        [
            "--ckpt", str(checkpoint), "--data", "highd", "--limit", "40", "--kept-s", "2", "3",
            "--delay-s", "1", "--out", str(out), f"paths.cache_dir={shared_cache_dir}",
        ]
    )  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "reaction delay 1 s" in printed and "| 2 | 40 |" in printed and "| 3 | 40 |" in printed
    payload = json.loads(out.with_suffix(".json").read_text())
    assert payload["delay_s"] == 1.0 and set(payload["rows"]) == {"2", "3"}
    assert set(payload["rows"]["2"]) == {
        "targets",
        "before_mean_m",
        "before_max_m",
        "violating",
        "after_mean_m",
    }
    with pytest.raises(SystemExit):
        main(["--ckpt", str(checkpoint), "--data", "highd", "--kept-s", "5"])
    assert "--kept-s must be within one step and 5 s, found [5.0]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--run", str(tmp_path)])  # a directory without checkpoints: one line, no traceback
    assert f"error: no checkpoints/best-*.ckpt under {tmp_path}" in capsys.readouterr().err


def test_time_causal_conditioning_passes_with_its_delay_and_still_reacts() -> None:
    """`plan_conditioning=time_causal`: enc reads the ego's constant velocity, the plan reaches
    the prior through the delayed gain g1 d(h - 1 s) only. With a gain of 0.5 at every step
    (the zero-initialised last layer set by hand), a target that can react does not move before
    h + 5 steps and moves after; one a lane aside never moves."""
    lane = 2 * REACTION_GATE_M + 0.5
    batch = straight_ahead(synthetic_batch(3, 3, seed=4), [0.0, 0.2, lane])
    torch.manual_seed(0)
    net = {**LEARNT_GAIN, "plan_conditioning": "time_causal", "plan_gain_signal": "deviation"}
    module = TrajectoryModule("epn", net=net).eval()
    gain = module.network.plan.gain
    assert not gain.instant and gain.gains[-1].out_features == 25  # g1 only, one per step
    torch.nn.init.constant_(gain.gains[-1].bias, 0.5)
    for steps in (5, 10, 15):
        out = dependence(module, batch, steps, delay_steps=5, rate_hz=RATE_HZ, seed=0)
        assert torch.equal(out["before"], torch.zeros(3))
        assert (out["after"][:2] < -0.1).all() and out["after"][2] == 0
        assert (dependence(module, batch, steps, 6, RATE_HZ, 0)["before"][:2] > 0).all()


def test_reacts_by_step_decides_from_the_plan_so_far_and_time_causal_passes_on_a_cut_in() -> None:
    """An ego a lane aside (4.5 m) that cuts into the target's lane from step 6 on: the target can
    react from the step the plan is within half a lane (step 8 here) on, and the time-causal
    model's prediction up to h + 5 steps does not move when the cut-in is braked after step h,
    even where the braked plan never enters the lane (whole-plan gating would flip)."""
    from epn_lightning.models.plan.causal import reacts_by_step

    batch = straight_ahead(synthetic_batch(2, 3, seed=5), [4.5, 4.5])
    lateral = (4.5 - 0.9 * (torch.arange(1, 26.0) - 5).clamp(min=0)).clamp(min=0.0)  # (Tf,) 4.5 .. 0
    batch.plan[..., 0] = lateral
    reacting = reacts_by_step(batch.plan, batch.ego_hist, REACTION_GATE_M)
    first = int(torch.nonzero(lateral.abs() < REACTION_GATE_M)[0])  # 0-based step index
    assert first == 7 and reacting[0].tolist() == [False] * first + [True] * (25 - first)
    behind = batch.ego_hist.clone()
    behind[..., 1] -= 40.0  # the ego behind the target at t: never reacting
    assert not reacts_by_step(batch.plan, behind, REACTION_GATE_M).any()
    torch.manual_seed(0)
    module = TrajectoryModule("epn", net={**LEARNT_GAIN, "plan_conditioning": "time_causal"}).eval()
    torch.nn.init.constant_(module.network.plan.gain.gains[-1].bias, 0.5)
    for steps in (3, 6, 12):
        out = dependence(module, batch, steps, delay_steps=5, rate_hz=RATE_HZ, seed=0)
        assert torch.equal(out["before"], torch.zeros(2))


def test_the_cut_in_term_moves_a_target_only_from_the_lane_entry_plus_the_delay() -> None:
    """`plan_gain_cut_in`: g2 c(h - 5 steps), c = 1 from the step the plan enters the target's
    lane (step index 7 here). With g2 = -0.1 network units (-1 m) and g1 = 0, a cut-in moves the
    prediction by -1 m longitudinally from step 12 on and by nothing before, against the same
    ego staying a lane aside; a follower whose lane the plan is in from its start has c = 0; the
    model stays causal in time on the cut-in."""
    from epn_lightning.models.plan.causal import cut_in_steps, reacts_by_step

    entered = torch.tensor([[False, False, True, True], [True, True, True, True]])
    assert cut_in_steps(entered).tolist() == [[False, False, True, True], [False] * 4]
    aside = straight_ahead(synthetic_batch(2, 3, seed=5), [4.5, 4.5])
    cut_in = straight_ahead(synthetic_batch(2, 3, seed=5), [4.5, 4.5])
    cut_in.plan[..., 0] = (4.5 - 0.9 * (torch.arange(1, 26.0) - 5).clamp(min=0)).clamp(min=0.0)
    assert cut_in_steps(reacts_by_step(cut_in.plan, cut_in.ego_hist, REACTION_GATE_M))[0].tolist() == (
        [False] * 7 + [True] * 18
    )
    torch.manual_seed(0)
    net = {
        **LEARNT_GAIN,
        "plan_conditioning": "time_causal",
        "plan_gain_cut_in": True,
        "plan_gain_signal": "deviation",
    }
    module = TrajectoryModule("epn", net=net).eval()
    gain = module.network.plan.gain
    assert gain.cut_in and gain.gains[-1].out_features == 2 * 25  # g1, g2 per step
    torch.nn.init.zeros_(gain.gains[-1].bias)
    torch.nn.init.constant_(gain.gains[-1].bias[25:], -0.1)
    with torch.no_grad():
        torch.manual_seed(3)
        kept, _ = module(aside)  # (B, K, Tf, 2) m
        torch.manual_seed(3)
        moved, _ = module(cut_in)
    shift = (moved - kept)[..., 1]  # (B, K, Tf) longitudinal
    torch.testing.assert_close(shift[..., :12], torch.zeros_like(shift[..., :12]))
    torch.testing.assert_close(shift[..., 12:], torch.full_like(shift[..., 12:], -1.0), atol=1e-4, rtol=0)
    for steps in (3, 6, 12):
        assert torch.equal(dependence(module, cut_in, steps, 5, RATE_HZ, 0)["before"], torch.zeros(2))
    follower = straight_ahead(synthetic_batch(2, 3, seed=5), [0.0, 0.2])
    assert not cut_in_steps(reacts_by_step(follower.plan, follower.ego_hist, REACTION_GATE_M)).any()


def test_the_cut_in_term_needs_a_gated_conditioning() -> None:
    from epn_lightning.errors import ConfigValueError

    with pytest.raises(ConfigValueError, match=r"model\.net\.plan_gain_cut_in.*plan_conditioning=paper"):
        TrajectoryModule("epn", net={**LEARNT_GAIN, "plan_conditioning": "paper", "plan_gain_cut_in": True})
    causal = TrajectoryModule(
        "epn",
        net={
            **LEARNT_GAIN,
            "plan_conditioning": "causal",
            "plan_gain_signal": "deviation",
            "plan_gain_cut_in": True,
        },
    )
    assert causal.network.plan.gain.instant and causal.network.plan.gain.gains[-1].out_features == 3 * 25


def test_time_causal_refuses_a_model_that_would_not_read_the_plan() -> None:
    """Under time_causal enc reads the ego's constant velocity, so without the plan gain and the
    fixed Newell reaction a model with the plan input would ignore the plan: refused, naming the
    key. With the fixed reaction it reads the plan; without the plan input nothing is refused."""
    from epn_lightning.errors import ConfigValueError

    blind = {**LEARNT_GAIN, "plan_conditioning": "time_causal", "plan_gain": False}
    expected = r"model\.net\.plan_gain: expected true under plan_conditioning=time_causal"
    with pytest.raises(ConfigValueError, match=expected):
        TrajectoryModule("epn", net=blind)
    fixed = TrajectoryModule("epn", net={**blind, "newell_reaction_fixed": True})
    assert fixed.network.plan.gain is None and fixed.network.plan.fixed_newell
    assert TrajectoryModule("epn_no_plan", net=blind).network.plan.gain is None
    assert TrajectoryModule("newell_following", net=blind).network.plan is None
