"""The restructured model (constant-input decoders, sparse conv1, shared target rows, per-mode
split MLPs) against the straightforward references in tests/reference_models.py: same outputs
and parameter gradients, float32 tolerance."""

from dataclasses import replace

import pytest
import torch

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models.decoders import ManeuverDecoder, TrajectoryDecoder
from epn_lightning.models.encoder import FeatureFusionEncoder, distinct_target_rows
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.models.plan.causal import causal_plan
from epn_lightning.models.social import SocialConv, scatter_to_grid
from epn_lightning.testing import synthetic_batch
from tests.net_settings import LEARNT_GAIN
from tests.reference_models import (
    decoder_reference,
    encoder_reference,
    endpoint_reference,
    maneuver_all_reference,
    repeat_samples,
)

ATOL = 1e-5


@pytest.fixture(autouse=True)
def _decoder_loop_always(monkeypatch: pytest.MonkeyPatch) -> None:
    """The constant-input loop for every size (small test batches would take nn.LSTM)."""
    monkeypatch.setattr(TrajectoryDecoder, "few_sequences", 0)


def shuffled_ids(batch):
    """The batch with its target ids permuted, so that sorted ids are not the batch order (as
    in real batches); a row-ordering slip in the shared-row encoding then shows."""
    batch.target_id = batch.target_id[
        torch.randperm(batch.batch_size, generator=torch.Generator().manual_seed(9))
    ]
    return batch


def _grads(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {name: p.grad.clone() for name, p in module.named_parameters() if p.grad is not None}


def _assert_same_grads(fast: dict[str, torch.Tensor], ref: dict[str, torch.Tensor]) -> None:
    assert fast.keys() == ref.keys()
    for name in fast:
        torch.testing.assert_close(fast[name], ref[name], atol=ATOL, rtol=1e-4, msg=name)


def test_constant_input_decoder_equals_nn_lstm_outputs_and_gradients() -> None:
    torch.manual_seed(0)
    dec = TrajectoryDecoder(input_size=40, hidden=32, future_steps=25)
    x = torch.randn(12, 40)
    fast = dec(x)
    fast.square().sum().backward()
    fast_grads = _grads(dec)
    dec.zero_grad()
    ref = decoder_reference(dec, x)
    ref.square().sum().backward()
    torch.testing.assert_close(fast, ref, atol=ATOL, rtol=1e-5)
    _assert_same_grads(fast_grads, _grads(dec))


@pytest.mark.parametrize("few_sequences", [0, 1000])
def test_decoder_paths_for_few_and_many_sequences_agree(
    few_sequences: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The loop (many sequences) and nn.LSTM over the repeated input (few) are the same numbers."""
    torch.manual_seed(7)
    dec = TrajectoryDecoder(input_size=12, hidden=8, future_steps=6)
    shared, per_mode = torch.randn(3, 9), torch.randn(3, 2, 3)
    monkeypatch.setattr(TrajectoryDecoder, "few_sequences", few_sequences)
    got = dec.forward_modes(shared, per_mode)
    concatenated = torch.cat([shared.unsqueeze(1).expand(-1, 2, -1), per_mode], dim=-1).reshape(6, 12)
    torch.testing.assert_close(
        got, decoder_reference(dec, concatenated).view(3, 2, 6, 2), atol=ATOL, rtol=1e-5
    )


@pytest.mark.parametrize("modes", [1, 6])
def test_one_sample_without_autograd_folds_its_shared_input_into_the_weights(
    modes: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Batch 1 at inference: nn.LSTM over [1, per_mode] with the shared projection as a weight
    column equals the decoder over the concatenated input; with autograd it is not taken."""
    torch.manual_seed(3)
    dec = TrajectoryDecoder(input_size=40 + 5, hidden=16, future_steps=25)
    monkeypatch.setattr(TrajectoryDecoder, "few_sequences", 48)
    taken: list[int] = []
    one_sample = TrajectoryDecoder._decode_one_sample
    monkeypatch.setattr(
        TrajectoryDecoder, "_decode_one_sample", lambda self, *a: taken.append(1) or one_sample(self, *a)
    )
    shared, per_mode = torch.randn(1, 40), torch.randn(1, modes, 5)  # (1, S), (1, K, F)
    concatenated = torch.cat([shared.unsqueeze(1).expand(-1, modes, -1), per_mode], dim=-1)[0]
    expected = decoder_reference(dec, concatenated).view(1, modes, 25, 2)
    with torch.no_grad():
        got = dec.forward_modes(shared, per_mode)
    assert taken == [1]
    torch.testing.assert_close(got, expected.detach(), atol=ATOL, rtol=1e-5)
    with torch.inference_mode():
        torch.testing.assert_close(
            dec.forward_modes(shared, per_mode), expected.detach(), atol=ATOL, rtol=1e-5
        )
    assert dec.forward_modes(shared, per_mode).requires_grad and taken == [1, 1]


def test_forward_modes_equals_concatenated_inputs() -> None:
    torch.manual_seed(1)
    dec = TrajectoryDecoder(input_size=30 + 4, hidden=16, future_steps=10)
    shared, per_mode = torch.randn(5, 30), torch.randn(5, 3, 4)  # (B, S), (B, K, F)
    concatenated = torch.cat([shared.unsqueeze(1).expand(-1, 3, -1), per_mode], dim=-1).reshape(15, 34)
    expected = decoder_reference(dec, concatenated).view(5, 3, 10, 2)
    torch.testing.assert_close(dec.forward_modes(shared, per_mode), expected, atol=ATOL, rtol=1e-5)


def test_maneuver_decode_all_equals_reference() -> None:
    torch.manual_seed(2)
    dec = ManeuverDecoder(enc_size=20, hidden=16, future_steps=25)
    head = type("Head", (), {"maneuver": dec})()
    model = type("Holder", (), {"network": type("Network", (), {"head": head})()})()
    enc = torch.randn(4, 20)
    torch.testing.assert_close(dec.decode_all(enc), maneuver_all_reference(model, enc), atol=ATOL, rtol=1e-5)


@pytest.mark.parametrize(("rows", "cols"), [(25, 5), (13, 3)])
def test_sparse_conv1_equals_dense_grid_convolution(rows: int, cols: int) -> None:
    torch.manual_seed(3)
    conv = SocialConv(8, conv1_channels=6, conv2_channels=4)
    # corner cells, a cell outside the grid (-1) and two vehicles sharing a cell
    cell = torch.tensor([0, cols - 1, rows * cols - 1, 7, 7, -1, cols * 2 + 1])
    sample = torch.tensor([0, 0, 1, 1, 1, 2, 2])
    features = torch.randn(7, 8, requires_grad=True)
    fast = conv.forward_cells(features, sample, cell, 3, rows, cols)
    (fast * torch.linspace(-1, 1, fast.numel()).view_as(fast)).sum().backward()
    fast_grads, fast_feature_grad = _grads(conv), features.grad.clone()
    conv.zero_grad()
    features.grad = None
    ref = conv(scatter_to_grid(features, sample, cell, 3, rows, cols))
    (ref * torch.linspace(-1, 1, ref.numel()).view_as(ref)).sum().backward()
    torch.testing.assert_close(fast, ref, atol=ATOL, rtol=1e-5)
    torch.testing.assert_close(fast_feature_grad, features.grad, atol=ATOL, rtol=1e-5)
    _assert_same_grads(fast_grads, _grads(conv))


def test_distinct_target_rows_groups_samples_of_one_target_row() -> None:
    batch = repeat_samples(synthetic_batch(4, 3, seed=0), torch.tensor([2, 0, 2, 1, 0, 2]))
    first, row = distinct_target_rows(batch)
    assert first.tolist() == [1, 3, 0]  # sorted by target id 0, 1, 2: first samples 1, 3, 0
    assert row.tolist() == [2, 0, 2, 1, 0, 2]


def test_distinct_target_rows_refuses_a_key_shared_by_different_histories() -> None:
    batch = synthetic_batch(3, 2, seed=0)
    batch.target_id[:] = 7
    with pytest.raises(ValueError, match="same \\(recording, target_id, frame\\)"):
        distinct_target_rows(batch)


@pytest.mark.parametrize("repeat", [True, False])
def test_encoder_on_distinct_rows_in_any_id_order_equals_reference(repeat: bool) -> None:
    torch.manual_seed(4)
    encoder = FeatureFusionEncoder(25, 5)
    batch = shuffled_ids(synthetic_batch(6, 15, seed=1))
    if repeat:
        batch = repeat_samples(batch, torch.tensor([3, 1, 4, 1, 5]))
    with torch.no_grad():
        torch.testing.assert_close(encoder(batch), encoder_reference(encoder, batch), atol=ATOL, rtol=1e-5)


@pytest.mark.parametrize("use_plan", [True, False])
def test_encoder_with_shared_rows_equals_per_sample_reference(use_plan: bool) -> None:
    torch.manual_seed(4)
    encoder = FeatureFusionEncoder(25, 5, use_plan=use_plan)
    batch = repeat_samples(
        shuffled_ids(synthetic_batch(6, 15, seed=1)), torch.tensor([0, 1, 1, 2, 3, 3, 3, 4, 5, 0])
    )
    fast = encoder(batch)
    fast.sum().backward()
    fast_grads = _grads(encoder)
    encoder.zero_grad()
    ref = encoder_reference(encoder, batch)
    ref.sum().backward()
    torch.testing.assert_close(fast, ref, atol=ATOL, rtol=1e-5)
    _assert_same_grads(fast_grads, _grads(encoder))


def _as_conditioned(model: TrajectoryModule, scaled: TrajectoryBatch) -> TrajectoryBatch:
    """`scaled` with the plan enc is conditioned on: under time_causal conditioning (the default)
    the ego's constant-velocity extrapolation for every target (the plan reaches the prior only
    through the gain, zero at the start), under causal that extrapolation for a target that
    cannot react."""
    path = model.network.plan
    if path is None or path.gate is None:
        return scaled
    if path.time_causal:
        return replace(scaled, plan=constant_velocity(scaled.ego_hist, scaled.plan.shape[1]))
    return replace(scaled, plan=causal_plan(scaled.plan, scaled.ego_hist, path.gate))


def _reference_forward(model: TrajectoryModule, batch, seed: int) -> tuple[torch.Tensor, torch.Tensor | None]:
    scaled = _as_conditioned(model, model.network.scaled(batch))
    enc = encoder_reference(model.network.encoder, scaled)
    prior = model.network.trajectory_prior(scaled)
    if model.spec.head_name == "maneuver":
        lat, lon = model.network.head.maneuver.classify(enc)
        return maneuver_all_reference(model, enc) + prior, model.network.head.maneuver.mode_probs(lat, lon)
    torch.manual_seed(seed)
    z = model.network.head.cvae.sample_prior(
        batch.batch_size, model.network.head.k, model.network.head.sigma_t, enc
    )
    return endpoint_reference(model, enc, z, prior)["pred"], None


@pytest.mark.parametrize("variant", ["epn", "epn_r", "epn_no_plan", "pcs_lstm_vam", "cs_lstm"])
def test_module_inference_equals_reference(variant: str) -> None:
    torch.manual_seed(5)
    model = TrajectoryModule(variant, net=LEARNT_GAIN).eval()  # the untrained gain adds nothing
    batch = repeat_samples(
        shuffled_ids(synthetic_batch(8, 15, seed=2)), torch.tensor([0, 1, 2, 3, 4, 5, 6, 7, 0, 3])
    )
    with torch.no_grad():
        torch.manual_seed(11)
        pred, probs = model(batch)
        ref_pred, ref_probs = _reference_forward(model, batch, seed=11)
    torch.testing.assert_close(pred, ref_pred * model.net_config.position_scale_m, atol=1e-4, rtol=1e-5)
    if ref_probs is None:
        assert probs is None
    else:
        torch.testing.assert_close(probs, ref_probs, atol=ATOL, rtol=1e-5)


@pytest.mark.parametrize("variant", ["epn", "pcs_lstm"])
def test_training_loss_gradients_equal_reference(variant: str) -> None:
    """The training objective through the fast paths and through the references: same loss and
    the same gradient for every parameter. Under causal conditioning with the gain on the ego's
    deviation, so that the gain can be called as a plain function of enc and the plan (the
    default's reaction terms have no fast path of their own)."""
    torch.manual_seed(6)
    causal = {**LEARNT_GAIN, "plan_conditioning": "causal", "plan_gain_signal": "deviation"}
    model = TrajectoryModule(variant, net=causal).train()
    batch = repeat_samples(
        shuffled_ids(synthetic_batch(8, 15, seed=3)), torch.tensor([0, 1, 2, 2, 3, 4, 5, 6, 7, 7])
    )
    torch.manual_seed(12)
    loss, _ = model.compute_loss(batch)
    loss.backward()
    fast_grads = _grads(model)
    model.zero_grad()

    scaled = _as_conditioned(model, model.network.scaled(batch))
    assert model.network.plan.gate is not None and not model.network.plan.time_causal
    enc = encoder_reference(model.network.encoder, scaled)
    prior = model.network.trajectory_prior(scaled)
    if model.network.plan.gain is not None:  # the gain on the ego's deviation (no fast path of its own)
        prior = prior + model.network.plan.gain(enc, scaled.plan)
    if variant == "pcs_lstm":
        lat, lon = model.network.head.maneuver.classify(enc)
        lat_1h = torch.nn.functional.one_hot(scaled.lat_label, 3).float()
        lon_1h = torch.nn.functional.one_hot(scaled.lon_label, 2).float()
        pred = (
            decoder_reference(model.network.head.maneuver.decoder, torch.cat([enc, lat_1h, lon_1h], -1))
            + prior[:, 0]
        )
        ref_loss = (
            torch.nn.functional.mse_loss(pred, scaled.fut)
            + torch.nn.functional.cross_entropy(lat, scaled.lat_label)
            + torch.nn.functional.cross_entropy(lon, scaled.lon_label)
        )
    else:
        torch.manual_seed(12)
        goal = scaled.fut[:, -1]
        mu, logvar = model.network.head.cvae.posterior(enc, goal - prior[:, 0, -1])
        z = model.network.head.cvae.reparameterize(mu, logvar).unsqueeze(1)
        out = endpoint_reference(model, enc, z, prior)
        kl = (-0.5 * (1.0 + logvar - mu.square() - logvar.exp()).sum(-1)).mean()
        ref_loss = (
            torch.nn.functional.mse_loss(out["pred"][:, 0], scaled.fut)
            + torch.nn.functional.mse_loss(out["g_hat"][:, 0], goal)
            + model.network.head.kl_weight * kl
            + model.network.head.recon_weight * torch.nn.functional.mse_loss(out["g_bar"][:, 0], goal)
        )
    ref_loss.backward()
    torch.testing.assert_close(loss, ref_loss, atol=ATOL, rtol=1e-5)
    _assert_same_grads(fast_grads, _grads(model))


OLD_KEYS: tuple[str, ...] = (
    "decoder.lstm.weight_ih_l0",
    "decoder.lstm.weight_hh_l0",
    "decoder.lstm.bias_ih_l0",
    "decoder.output.weight",
    "encoder.social.nei.net.0.weight",
    "encoder.social.plan.net.3.bias",
    "cvae.latent_decoder.0.weight",
    "correction.decoder.0.weight",
    "encoder.history.position.lstm.weight_ih_l0",
)
"""Parameter names of checkpoints written before the restructuring (and before the heads)."""


def oldest_name(key: str) -> str:
    """A parameter's name in checkpoints written before the heads and the network were modules:
    `network.` dropped, and the head's weights at the top level."""
    key = key.removeprefix("network.")
    return key.removeprefix("head.")


def test_state_dict_keys_are_unchanged_or_mapped() -> None:
    """Checkpoints written before the restructuring load: the encoder's parameter names are the
    same under `network.`, the head's under `network.head.`, the plan gain's under
    `network.plan.gain.`, and a state dict with the oldest names loads exactly."""
    no_gain = {**LEARNT_GAIN, "plan_gain": False, "plan_conditioning": "causal"}
    model = TrajectoryModule("epn", net=no_gain)
    keys = set(model.state_dict())
    for expected in OLD_KEYS:
        head_key = expected.startswith(("decoder.", "cvae.", "correction."))
        assert (f"network.head.{expected}" if head_key else f"network.{expected}") in keys
    old_style = {oldest_name(key): value.clone() + 1.0 for key, value in model.state_dict().items()}
    assert set(OLD_KEYS) <= set(old_style)
    fresh = TrajectoryModule("epn", net=no_gain)
    fresh.load_state_dict(old_style)  # strict: every old key is mapped, none missing
    for key, value in fresh.state_dict().items():
        assert torch.equal(value, old_style[oldest_name(key)]), key
    gained = TrajectoryModule("epn", net=LEARNT_GAIN)
    before = {
        key.replace("network.plan.gain.", "plan_gain.").removeprefix("network."): value + 1.0
        for key, value in gained.state_dict().items()
    }
    gained.load_state_dict(before)  # the gain's earlier name, plan_gain.*
    torch.testing.assert_close(gained.network.plan.gain.gains[0].weight, before["plan_gain.gains.0.weight"])


def test_inference_on_a_bundled_sample_batch_equals_reference(shared_cache_dir) -> None:
    """A real batch (the bundled highD-format sample's shuffled train loader: real neighbour
    counts, target ids in no particular order) through the fast paths and the references."""
    from epn_lightning.data.datamodule import HighDDataModule

    dm = HighDDataModule(cache_dir=str(shared_cache_dir), batch_size=64, shuffle_seed=42)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    torch.manual_seed(42)
    model = TrajectoryModule("epn", net=LEARNT_GAIN).eval()  # the untrained gain adds nothing
    with torch.no_grad():
        torch.manual_seed(8)
        pred, _ = model(batch)
        ref_pred, _ = _reference_forward(model, batch, seed=8)
    torch.testing.assert_close(pred, ref_pred * model.net_config.position_scale_m, atol=1e-4, rtol=1e-5)


@pytest.mark.parametrize("grad", [True, False])
def test_lstm_constant_input_equals_nn_lstm_with_and_without_autograd(grad: bool) -> None:
    """Both code paths of lstm_constant_input (autograd, and the in-place inference loop) give
    nn.LSTM's hidden states over T copies of the input."""
    from epn_lightning.models.decoders import lstm_constant_input

    torch.manual_seed(3)
    lstm = torch.nn.LSTM(7, 16, batch_first=True)
    x = torch.randn(60, 7)  # (M, I)
    with torch.set_grad_enabled(grad):
        expected, _ = lstm(x.unsqueeze(1).expand(-1, 9, -1))  # (M, 9, 16)
        gates = x @ lstm.weight_ih_l0.t() + lstm.bias_ih_l0 + lstm.bias_hh_l0  # (M, 64)
        got = lstm_constant_input(lstm, gates, 9)
    assert got.shape == (60, 9, 16) and got.requires_grad == grad
    torch.testing.assert_close(got, expected, atol=1e-6, rtol=1e-5)
    if grad:  # the recurrent weights' gradient through the one-GEMM step equals nn.LSTM's
        (w_hh_expected,) = torch.autograd.grad(expected.square().sum(), lstm.weight_hh_l0)
        (w_hh_got,) = torch.autograd.grad(got.square().sum(), lstm.weight_hh_l0)
        torch.testing.assert_close(w_hh_got, w_hh_expected, atol=1e-5, rtol=1e-4)
