"""Component tests of the model building blocks (shapes, hand-computed values, masking)."""

import math

import pytest
import torch

from epn_lightning.data.config import GridConfig
from epn_lightning.errors import ConfigValueError
from epn_lightning.models import (
    VARIANTS,
    ConstantVelocity,
    EndpointCorrection,
    EndpointCVAE,
    FeatureFusionEncoder,
    HistoryEncoder,
    ManeuverDecoder,
    NetConfig,
    SocialConv,
    SocialPooling,
    StreamEncoder,
    TrajectoryDecoder,
    kl_to_standard_normal,
    scatter_to_grid,
)
from epn_lightning.models.build import variant_spec
from epn_lightning.models.heads import RuleHead
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.testing import synthetic_batch
from tests.net_settings import LEARNT_GAIN

LANE_GRID = GridConfig(kind="lane", rows=13, cols=3)


def test_scatter_places_features_in_their_cells() -> None:
    features = torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]])  # (N=4, C=2)
    sample = torch.tensor([0, 1, 1, 1])
    cell = torch.tensor([7, 0, 0, -1])  # 7 = row 2, col 1 on a 3 x 3 grid; -1 = outside
    grid = scatter_to_grid(features, sample, cell, batch_size=2, rows=3, cols=3)  # (2, 2, 3, 3)
    expected = torch.zeros(2, 2, 3, 3)
    expected[0, :, 2, 1] = torch.tensor([1.0, 2.0])
    expected[1, :, 0, 0] = torch.tensor([8.0, 10.0])  # two vehicles in one cell are summed
    assert torch.equal(grid, expected)


@pytest.mark.parametrize(
    ("rows", "cols", "conv_shape", "pooled"), [(25, 5, (10, 3), 6 * 3), (13, 3, (4, 1), 3)]
)
def test_social_conv_shapes(rows: int, cols: int, conv_shape: tuple[int, int], pooled: int) -> None:
    conv = SocialConv(64)
    assert conv.output_shape(rows, cols) == conv_shape
    assert conv(torch.zeros(2, 64, rows, cols)).shape == (2, 16, *conv_shape)
    with_plan = SocialPooling(64, 64, rows, cols)
    without_plan = SocialPooling(64, None, rows, cols)
    assert with_plan.out_features == 2 * 16 * pooled
    assert without_plan.out_features == 16 * pooled
    out = with_plan(torch.randn(2, 64, rows, cols), torch.randn(2, 64, rows, cols))
    assert out.shape == (2, with_plan.out_features)


def test_social_conv_rejects_a_too_small_grid() -> None:
    with pytest.raises(ValueError, match="grid 3x2 is too small"):
        SocialConv(8).output_shape(3, 2)


def test_stream_encoder_ignores_invalid_steps() -> None:
    enc = StreamEncoder(2, embedding=8, hidden=16)
    x = torch.randn(3, 15, 2)
    valid = torch.arange(15).expand(3, 15) >= torch.tensor([[0], [4], [10]])  # leading steps unseen
    changed = x.masked_fill(~valid.unsqueeze(-1), 123.0)
    assert enc(x, valid).shape == (3, 16)
    assert torch.equal(enc(x, valid), enc(changed, valid))
    assert not torch.allclose(enc(x), enc(changed))


def test_history_encoder_without_speed_ignores_speed() -> None:
    enc = HistoryEncoder(use_speed=False, use_accel=True, embedding=8, hidden=16, fused_size=12)
    pos, speed, accel = torch.randn(5, 15, 2), torch.randn(5, 15), torch.randn(5, 15)
    out = enc(pos, speed, accel)
    assert out.shape == (5, 12)
    assert torch.equal(out, enc(pos, speed + 10.0, accel))
    assert not torch.allclose(out, enc(pos, speed, accel + 10.0))
    assert enc.speed is None and enc.fuse[0].in_features == 2 * 16


def test_feature_fusion_encoder_shapes_and_invariances() -> None:
    batch = synthetic_batch(4, 6, seed=1)
    enc = FeatureFusionEncoder(25, 5)
    out = enc(batch)
    assert out.shape == (4, 2 * 16 * 6 * 3 + 32)
    assert enc.out_features == out.shape[1]
    # neighbour values at not-yet-observed steps do not leak into enc
    batch.nbr_hist = batch.nbr_hist.masked_fill(~batch.nbr_valid.unsqueeze(-1), 50.0)
    batch.nbr_speed = batch.nbr_speed.masked_fill(~batch.nbr_valid, 50.0)
    assert (~batch.nbr_valid).any()
    assert torch.allclose(enc(batch), out, atol=1e-6)
    # the social tensor does not depend on the order of the neighbours
    perm = torch.randperm(batch.nbr_cell.numel())
    for name in ("nbr_hist", "nbr_speed", "nbr_accel", "nbr_valid", "nbr_sample", "nbr_cell"):
        setattr(batch, name, getattr(batch, name)[perm])
    assert torch.allclose(enc(batch), out, atol=1e-5)


def test_feature_fusion_encoder_lane_grid_without_plan() -> None:
    batch = synthetic_batch(4, 3, grid=LANE_GRID, seed=2)
    enc = FeatureFusionEncoder(13, 3, use_plan=False)
    assert enc.plan is None
    assert enc(batch).shape == (4, 16 * 3 + 32)
    batch.plan = batch.plan + 5.0
    assert enc(batch).shape == (4, enc.out_features)


def test_kl_of_hand_values() -> None:
    zero = torch.zeros(3, 4)
    assert kl_to_standard_normal(zero, zero).item() == 0.0
    # per dim: 0.5 * (sigma^2 + mu^2 - 1 - log sigma^2); mu = 1, sigma^2 = e -> 0.5 * (e + 1 - 1 - 1)
    per_dim = 0.5 * (math.e - 1.0)
    assert kl_to_standard_normal(torch.ones(3, 4), torch.ones(3, 4)).item() == pytest.approx(4 * per_dim)


def test_cvae_and_correction_shapes() -> None:
    cvae = EndpointCVAE(enc_size=20, latent_dim=16)
    enc, goal = torch.randn(5, 20), torch.randn(5, 2)
    mu, logvar = cvae.posterior(enc, goal)
    assert mu.shape == logvar.shape == (5, 16)
    assert cvae.encode_endpoint(goal).shape == (5, 16)
    assert cvae.decode(enc, cvae.reparameterize(mu, logvar).unsqueeze(1)).shape == (5, 1, 2)
    z = cvae.sample_prior(5, 6, 1.3, enc)
    assert z.shape == (5, 6, 16)
    endpoints = cvae.decode(enc, z)  # (5, 6, 2)
    assert endpoints.shape == (5, 6, 2)
    assert EndpointCorrection(20, 16)(enc, cvae.encode_endpoint(endpoints)).shape == (5, 6, 2)


def test_trajectory_decoder_cumulates_displacements() -> None:
    dec = TrajectoryDecoder(input_size=7, hidden=16, future_steps=25)
    with torch.no_grad():
        dec.output.weight.zero_()
        dec.output.bias.copy_(torch.tensor([0.5, 2.0]))
    out = dec(torch.randn(3, 7))
    steps = torch.arange(1, 26, dtype=torch.float32).view(1, 25, 1)
    assert out.shape == (3, 25, 2)
    assert torch.allclose(out, steps * torch.tensor([0.5, 2.0]).expand(3, 25, 2))


def test_maneuver_decoder_probs_and_modes() -> None:
    dec = ManeuverDecoder(enc_size=10, hidden=16, future_steps=25)
    lat_logits = torch.zeros(2, 3)
    lon_logits = torch.tensor([[0.0, math.log(3.0)], [0.0, 0.0]])
    probs = dec.mode_probs(lat_logits, lon_logits)  # lateral-major: (lat0 lon0, lat0 lon1, lat1 lon0, ...)
    expected = torch.tensor([[1 / 12, 3 / 12] * 3, [1 / 6] * 6])
    assert torch.allclose(probs, expected)
    enc = torch.randn(2, 10)
    all_modes = dec.decode_all(enc)  # (2, 6, 25, 2)
    assert all_modes.shape == (2, 6, 25, 2)
    lat, lon = torch.tensor([2, 1]), torch.tensor([1, 0])
    single = dec.decode(enc, lat, lon)
    assert torch.allclose(all_modes[0, 2 * 2 + 1], single[0], atol=1e-6)
    assert torch.allclose(all_modes[1, 1 * 2 + 0], single[1], atol=1e-6)


def test_constant_velocity_hand_example() -> None:
    hist = torch.tensor([[[0.0, -4.0], [0.1, -2.0], [0.0, 0.0]]])  # last step (-0.1, +2.0)
    pred = ConstantVelocity(future_steps=3)(hist)
    assert torch.allclose(pred, torch.tensor([[[[-0.1, 2.0], [-0.2, 4.0], [-0.3, 6.0]]]]))


def test_variant_table() -> None:
    assert len(VARIANTS) == 13
    ablation = [name for name, spec in VARIANTS.items() if spec.use_plan and not spec.is_baseline]
    assert ablation[-1] == "epn_paper" and VARIANTS["epn_paper"].net == {
        "plan_conditioning": "paper",
        "plan_gain_signal": "deviation",
        "reaction_model": "newell",
        **LEARNT_GAIN,  # as measured: the learnt gain, no reaction at gain 1
    }
    ablation = ablation[:-1]  # the paper's six rows of Table 4 (EPN conditioned time-causally)
    labels = {name: spec.label for name, spec in VARIANTS.items()}
    assert labels["pcs_lstm_vam"] == "PCS-LSTM (V+A+M)" and labels["epn_r"] == "EPN (R)"
    protocols = {name: spec.protocol for name, spec in VARIANTS.items()}
    assert [protocols[v] for v in ablation] == ["most_likely"] * 3 + ["best_of_k"] * 3
    assert protocols["constant_velocity"] == "unimodal" and protocols["cs_lstm"] == "most_likely"
    assert (
        protocols["lane_keeping"]
        == protocols["plan_following"]
        == protocols["newell_following"]
        == "unimodal"
    )
    inputs = {n: (s.use_speed, s.use_accel, s.use_plan) for n, s in VARIANTS.items()}
    assert inputs["pcs_lstm"] == (False, False, True) and inputs["pcs_lstm_v"] == (True, False, True)
    assert inputs["cs_lstm"] == (False, False, False) and inputs["epn_no_plan"] == (True, True, False)
    assert VARIANTS["epn"].correction and not VARIANTS["epn_r"].correction
    assert VARIANTS["epn"].net == {} and VARIANTS["epn_paper"].correction


def test_variant_and_net_errors() -> None:
    with pytest.raises(ValueError, match="unknown model variant 'epm'"):
        variant_spec("epm", {})
    with pytest.raises(ValueError, match=r"unknown model.net settings \['hidden'\]"):
        NetConfig.from_dict({"hidden": 3})
    assert NetConfig.from_dict({"end_hidden": [4, 4]}).end_hidden == (4, 4)


class StandStill(RuleHead):
    """A head of a user's own package: every target stays where it is at t."""

    def predict(self, inputs, z=None):  # noqa: ANN001, ANN201 - the TrajectoryHead interface
        batch = inputs.batch
        return torch.zeros_like(batch.fut).unsqueeze(1), None  # (B, 1, Tf, 2)


def test_a_head_is_found_by_its_target_even_outside_the_package() -> None:
    """head._target_ is imported as Hydra would: a TrajectoryHead of the user's own module works;
    anything else is refused naming the key."""
    model = TrajectoryModule(
        "stand_still",
        inputs={"speed": False, "accel": False, "plan": False},
        head={"_target_": f"{__name__}.StandStill"},
        protocol="unimodal",
    )
    batch = synthetic_batch(4, 2)
    pred, probs = model(batch)
    assert isinstance(model.network.head, StandStill) and probs is None
    assert torch.equal(pred, torch.zeros(4, 1, 25, 2))
    for target in ("os.path.join", "epn_lightning.models.heads.Nothing", "nosuchmodule.Head", "EndpointHead"):
        with pytest.raises(ConfigValueError, match="model.head._target_"):
            TrajectoryModule("x", inputs={}, head={"_target_": target}, protocol="unimodal")
