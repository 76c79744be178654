"""model.net.reaction_free_path=network: the reaction to the plan holds back the network's own
prediction under the ego's constant velocity (the head's `own_path`), not the trajectory prior;
by hand against Krauss's reaction on that path, in time order, not trained through, the same on
the what-if fast path, and refused where that prediction would read the plan."""

import pytest
import torch

from epn_lightning.errors import ConfigValueError
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.plan.causal import REACTION_GATE_M
from epn_lightning.models.plan.krauss import krauss_reaction
from tests.net_settings import LEARNT_GAIN
from tests.test_krauss_reaction import SUMO, TF, assert_causal_at_one_step, ego, model_batch, reaction

NETWORK_FREE = {
    "plan_gain": False,
    "newell_reaction_fixed": True,
    "reaction_free_path": "network",
    "krauss_headroom_mps": 0.0,
}
"""The default (time_causal, the plan reaching the prediction only through Krauss's reaction on
the network's own path) without the headroom, so that SUMO's constants give the hand reaction."""


def hand_shift(batch, plan: torch.Tensor, free: torch.Tensor) -> torch.Tensor:
    """Krauss's reaction (B, Tf) in metres to `plan` (B, Tf, 2) with `free` (B, Tf) as the free path."""
    cv = constant_velocity(batch.ego_hist, TF)
    return krauss_reaction(plan, cv, batch.ego_hist, free, REACTION_GATE_M, SUMO)  # SUMO is in metres


def shifts_under_a_stop(variant: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """An untrained `variant` with NETWORK_FREE, the two targets of `model_batch(20)`: its modes
    under the ego's constant velocity (B, K, Tf, 2) and their probabilities (B, K) or None, the
    longitudinal shift of each mode under a stopping plan (B, K, Tf), and the stopping plan."""
    torch.manual_seed(0)
    module = TrajectoryModule(variant, net=NETWORK_FREE).eval()
    batch, lateral = model_batch(20.0)
    stopping = ego(20.0, 1.0)[1].expand(2, -1, -1) + lateral  # (B, Tf, 2)
    network = module.network
    with torch.no_grad():
        context = network.encode(batch)
        z = network.head.latent_samples(2, None, batch.hist)
        pred, probs = network.predict(context, torch.stack([batch.plan, stopping]), z)  # (2, B, K, Tf, 2)
    return pred[0], None if probs is None else probs[0], (pred[1] - pred[0])[..., 1], stopping


def test_the_reaction_holds_back_the_decode_at_the_latent_mean_under_the_egos_constant_velocity() -> None:
    """EPN's own path is its trajectory at z = 0 under the ego's constant velocity (where the
    reaction is 0): every mode of the follower 20 m behind the stopping ego moves by Krauss's
    reaction on that path, which is not the reaction on its lane-keeping prior; the target a lane
    aside does not move."""
    torch.manual_seed(0)
    module = TrajectoryModule("epn", net=NETWORK_FREE).eval()
    network = module.network
    batch, _ = model_batch(20.0)
    with torch.no_grad():
        context = network.encode(batch)
        central, _ = network.predict(
            context, batch.plan.unsqueeze(0), torch.zeros(2, 1, 16)
        )  # (1, B, 1, Tf, 2)
    _, _, shift, stopping = shifts_under_a_stop("epn")
    expected = hand_shift(batch, stopping, central[0, :, 0, :, 1])  # (B, Tf)
    torch.testing.assert_close(shift[0], expected[0].expand_as(shift[0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(shift[1], torch.zeros_like(shift[1]), atol=1e-5, rtol=0)
    assert float((expected[0] - reaction(*ego(20.0, 1.0))).abs().max()) > 0.05  # not the prior's


def test_the_maneuver_heads_own_path_is_its_probability_weighted_mean() -> None:
    """PCS-LSTM's own path is its six manoeuvre trajectories weighed by their probabilities."""
    modes, probs, shift, stopping = shifts_under_a_stop("pcs_lstm")
    batch, _ = model_batch(20.0)
    weighted = (probs[..., None] * modes[..., 1]).sum(dim=1)  # (B, Tf)
    expected = hand_shift(batch, stopping, weighted)
    torch.testing.assert_close(shift[0], expected[0].expand_as(shift[0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(shift[1], torch.zeros_like(shift[1]), atol=1e-5, rtol=0)


def test_the_network_free_path_stays_causal_in_time_and_is_not_trained_through() -> None:
    """17.5 m behind: braking the plan after step h moves nothing at steps 1 .. h + 1, and the
    follower at h + 2. In training the free path carries no gradient, while the head's own path
    it is read from does."""
    torch.manual_seed(0)
    module = TrajectoryModule("epn", net=NETWORK_FREE).eval()
    assert_causal_at_one_step(module)
    module.train()
    network = module.network
    enc = torch.randn(2, network.plan.enc_size, requires_grad=True)
    prior = torch.zeros(2, 1, TF, 2)
    assert network.head.own_path(enc, prior).requires_grad
    assert not network.plan.free_path(enc, prior, network.head.own_path).requires_grad


def test_the_what_if_fast_path_gives_the_full_outputs_with_the_network_free_path() -> None:
    """Decoding each target once per plan it can tell apart gives what decoding every row gives."""
    from epn_lightning.benchmarks.whatif import candidate_plans, synthetic_scene
    from epn_lightning.predict import Predictor

    torch.manual_seed(0)
    module = TrajectoryModule("epn", net={"reaction_free_path": "network"}).eval()
    network = module.network
    scene = synthetic_scene()
    rel = candidate_plans(scene, 4).float().unsqueeze(1) - scene.origin.float().view(1, -1, 1, 2)
    z = Predictor(module).latent_samples(scene.num_targets, seed=2)
    with torch.no_grad():
        context = network.encode(scene.batch, distinct=True)
        fast, _ = network.predict(context, rel, z, distinct_plans=True)
        full, _ = network.predict(context, rel, z)
    torch.testing.assert_close(fast, full, atol=1e-5, rtol=1e-6)


def test_the_free_path_is_a_checked_choice_and_only_under_time_causal() -> None:
    with pytest.raises(ConfigValueError, match=r"model\.net\.reaction_free_path.*prior.*network"):
        TrajectoryModule("epn", net={"reaction_free_path": "learnt"})
    for conditioning in ("causal", "paper"):
        with pytest.raises(ConfigValueError, match=r"model\.net\.reaction_free_path.*time_causal"):
            TrajectoryModule("epn", net={"reaction_free_path": "network", "plan_conditioning": conditioning})
    from epn_lightning.checkpoints import NET_SETTINGS_ADDED

    assert NET_SETTINGS_ADDED["reaction_free_path"] == "prior"
    assert TrajectoryModule("epn").network.plan.network_free  # the default
    assert not TrajectoryModule("epn", net=LEARNT_GAIN).network.plan.network_free
