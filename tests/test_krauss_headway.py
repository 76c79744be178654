"""model.net.krauss_tau_learnt: Krauss's headway per target, learnt from enc; by hand, row by
row against the fixed constant, within its range, trained end to end, in time order, refused
without Krauss's reaction."""

import pytest
import torch

from epn_lightning.errors import ConfigValueError
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.plan.causal import REACTION_GATE_M
from epn_lightning.models.plan.krauss import HEADWAY_RANGE, KraussHeadway, KraussParams, krauss_reaction
from tests.test_krauss_reaction import SUMO, TF, H, assert_causal_at_one_step, ego, model_batch, reaction

LEARNT = {"plan_gain": False, "newell_reaction_fixed": True, "krauss_tau_learnt": True}
"""time_causal (the default) with the plan reaching the prediction only through Krauss's
reaction, whose headway is learnt."""


def per_row_reaction(taus: list[float], params: KraussParams = SUMO) -> torch.Tensor:
    """krauss_reaction (B, Tf) for B copies of the ego 20 m ahead stopping after a 1 m step,
    row b with headway taus[b]."""
    hist, plan = ego(20.0, 1.0)
    rows = len(taus)
    hist, plan = hist.expand(rows, -1, -1), plan.expand(rows, -1, -1)
    free = (2.0 * H).expand(rows, -1)  # (B, Tf) 10 m/s
    cv = constant_velocity(hist, TF)
    return krauss_reaction(plan, cv, hist, free, REACTION_GATE_M, params, torch.tensor(taus))


def test_a_longer_headway_by_hand() -> None:
    """tau 1.6 s, emergency braking 20 m/s^2, 20 m behind the ego, both at 10 m/s. Step 1 reads
    the ego at t in both worlds: gap 12.5, safe 10 + (12.5 - 16) / (20 / 9 + 1.6) = 9.0843 m/s,
    so it already falls back, equally in both (shift 0), to y = 1.8169. Step 2, the ego after a
    1 m step (5 m/s, 21 m): gap 11.6831, safe 5 + (11.6831 - 8) / (14.0843 / 9 + 1.6) = 6.1637;
    under constant velocity (10 m/s, 22 m): gap 12.6831, safe 10 - 3.3169 / (19.0843 / 9 + 1.6)
    = 9.1085. Shift (6.1637 - 9.1085) * 0.2 = -0.5889 m."""
    params = KraussParams(**{**SUMO.__dict__, "emergency_mps2": 20.0})
    shift = per_row_reaction([1.6], params)[0]
    assert shift[0] == 0
    torch.testing.assert_close(shift[1], torch.tensor(-0.58895), atol=1e-4, rtol=0)


def test_each_row_reacts_with_its_own_headway() -> None:
    """Rows with headways 0.6, 1.0 and 1.6 s give what the fixed constant gives for each, and
    the three reactions differ."""
    shifts = per_row_reaction([0.6, 1.0, 1.6])
    for row, tau in enumerate((0.6, 1.0, 1.6)):
        fixed = reaction(*ego(20.0, 1.0), KraussParams(**{**SUMO.__dict__, "tau_s": tau}))
        torch.testing.assert_close(shifts[row], fixed, atol=1e-5, rtol=0)
    assert float((shifts[0] - shifts[1]).abs().max()) > 0.1
    assert float((shifts[2] - shifts[1]).abs().max()) > 0.1


def test_the_headway_starts_at_its_constant_and_stays_within_its_range() -> None:
    headway = KraussHeadway(enc_size=5, hidden=8, slope=0.1, tau_s=1.2)
    enc = torch.randn(4, 5)
    torch.testing.assert_close(headway(enc), torch.full((4,), 1.2))
    last = headway.mlp[-1]
    for bias, expected in ((100.0, 1.2 * HEADWAY_RANGE), (-100.0, 1.2 / HEADWAY_RANGE)):
        torch.nn.init.constant_(last.bias, bias)
        torch.testing.assert_close(headway(enc), torch.full((4,), expected))


def test_an_untrained_learnt_headway_predicts_as_the_fixed_one_and_is_trained_by_the_followers_loss() -> None:
    """With the same weights, the learnt headway's untrained module predicts what the fixed one
    does. A longer headway changes the follower's reaction to the stopping ego (it already
    falls back under the ego's constant velocity, so by less) and leaves the target a lane aside
    where it was. A loss on the follower's shift reaches the headway."""
    torch.manual_seed(0)
    learnt = TrajectoryModule("epn", net=LEARNT).eval()
    fixed = TrajectoryModule("epn", net={**LEARNT, "krauss_tau_learnt": False}).eval()
    missing, unexpected = learnt.load_state_dict(fixed.state_dict(), strict=False)
    assert not unexpected and missing and all(".headway." in key for key in missing)
    batch, lateral = model_batch(20.0)
    stopping = ego(20.0, 1.0)[1].expand(2, -1, -1) + lateral  # (B, Tf, 2)
    plans = torch.stack([batch.plan, stopping])  # (2, B, Tf, 2)

    def shift(module: TrajectoryModule) -> torch.Tensor:
        network = module.network
        context = network.encode(batch)
        torch.manual_seed(1)
        z = network.head.latent_samples(2, None, batch.hist)
        pred, _ = network.predict(context, plans, z)  # (2, B, K, Tf, 2)
        return (pred[1] - pred[0])[..., 1]  # (B, K, Tf)

    with torch.no_grad():
        torch.testing.assert_close(shift(learnt), shift(fixed), atol=1e-5, rtol=0)
        torch.nn.init.constant_(learnt.network.plan.headway.mlp[-1].bias, 100.0)  # tau 2 s
        longer, base = shift(learnt), shift(fixed)
    assert float((longer[0] - base[0]).abs().max()) > 0.5
    torch.testing.assert_close(longer[1], torch.zeros_like(longer[1]), atol=1e-5, rtol=0)
    torch.nn.init.constant_(learnt.network.plan.headway.mlp[-1].bias, 0.0)
    shift(learnt)[0].sum().backward()
    assert float(learnt.network.plan.headway.mlp[-1].weight.grad.abs().sum()) > 0


def test_a_learnt_headway_keeps_the_reaction_causal_in_time() -> None:
    """17.5 m behind, headways varying with enc: braking the plan after step h moves nothing at
    steps 1 .. h + 1, and the follower at h + 2."""
    torch.manual_seed(0)
    module = TrajectoryModule("epn", net=LEARNT).eval()
    torch.nn.init.normal_(module.network.plan.headway.mlp[-1].weight, std=0.5)
    with torch.no_grad():
        taus = module.network.plan.tau(torch.randn(3, module.network.plan.enc_size))
    assert float(taus.std()) > 0
    assert_causal_at_one_step(module)


def test_the_learnt_headway_needs_krauss_and_older_checkpoints_keep_the_constant() -> None:
    with pytest.raises(ConfigValueError, match=r"model\.net\.krauss_tau_learnt.*reaction_model=krauss"):
        TrajectoryModule("epn", net={**LEARNT, "reaction_model": "newell"})
    from epn_lightning.checkpoints import NET_SETTINGS_ADDED

    assert NET_SETTINGS_ADDED["krauss_tau_learnt"] is False
    assert TrajectoryModule("epn").network.plan.headway is None
    assert TrajectoryModule("epn_no_plan", net=LEARNT).network.plan.headway is None
