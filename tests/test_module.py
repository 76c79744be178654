"""TrajectoryModule: variants, losses, sampling, Lightning loops, checkpoints and the model configs."""

from pathlib import Path

import lightning as L
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import open_dict
from torch.utils.data import DataLoader

from epn_lightning.conf_path import CONFIG_DIR
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.config import GridConfig
from epn_lightning.models import VARIANTS, TrajectoryModule
from epn_lightning.models.priors import residual_prior
from epn_lightning.models.settings import shape_differences
from epn_lightning.schemas import register_schemas
from epn_lightning.testing import synthetic_batch
from epn_lightning.testpass import TestPassValues
from tests.net_settings import LEARNT_GAIN

CONF_DIR = Path(CONFIG_DIR)


def small_batch(seed: int = 0, grid: GridConfig | None = None, speed_scale: float = 1.0) -> TrajectoryBatch:
    """B = 4 samples, 3 neighbours each; slow targets keep the losses in a readable range."""
    batch = synthetic_batch(4, 3, grid=grid, seed=seed)
    for name in ("hist", "fut", "plan"):
        setattr(batch, name, getattr(batch, name) * speed_scale)
    return batch


def straight_line_batch(speed: float = 12.5, lateral: float = 0.3) -> TrajectoryBatch:
    """Constant velocity (lateral, speed) m/s at 5 Hz: history and future on one straight line."""
    batch = small_batch()
    velocity = torch.tensor([lateral, speed])
    batch.hist = (torch.arange(-14, 1, dtype=torch.float32) * 0.2).view(1, 15, 1) * velocity
    batch.fut = (torch.arange(1, 26, dtype=torch.float32) * 0.2).view(1, 25, 1) * velocity
    batch.hist, batch.fut = batch.hist.expand(4, 15, 2).clone(), batch.fut.expand(4, 25, 2).clone()
    return batch


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_forward_shapes(variant: str) -> None:
    model = TrajectoryModule(variant).eval()
    pred, probs = model(small_batch())
    modes = {"endpoint": 6, "maneuver": 6}.get(VARIANTS[variant].head_name, 1)
    assert model.num_modes == modes
    assert pred.shape == (4, modes, 25, 2)
    assert model.label == VARIANTS[variant].label and model.protocol == VARIANTS[variant].protocol
    if VARIANTS[variant].head_name == "maneuver":
        assert probs.shape == (4, 6)
        assert torch.allclose(probs.sum(dim=1), torch.ones(4))
    else:
        assert probs is None


def test_lane_grid_13x3_and_k() -> None:
    model = TrajectoryModule("epn", grid_rows=13, grid_cols=3, k=10).eval()
    pred, _ = model(small_batch(grid=GridConfig(kind="lane", rows=13, cols=3)))
    assert pred.shape == (4, 10, 25, 2) and model.num_modes == 10


def test_epn_overfits_one_batch() -> None:
    model = TrajectoryModule("epn")
    batch = small_batch(speed_scale=0.3)
    optimizer = torch.optim.Adam(model.parameters(), lr=2e-3)
    first = None
    for _ in range(200):
        optimizer.zero_grad()
        loss, _ = model.compute_loss(batch)
        loss.backward()
        optimizer.step()
        first = loss.item() if first is None else first
    assert loss.item() < 0.01 * first


def test_eval_latent_samples_have_sigma_t_spread() -> None:
    model = TrajectoryModule("epn", sigma_t=1.3, k=6).eval()
    with torch.no_grad():
        enc = model.network.encoder(synthetic_batch(64, 2, seed=3))
        out = model.network.head.endpoint_outputs(enc)
    z = out["z"]  # (64, 6, 16): 6144 draws
    assert z.shape == (64, 6, 16) and out["pred"].shape == (64, 6, 25, 2)
    assert abs(z.std().item() - 1.3) < 0.05 * 1.3
    assert abs(z.mean().item()) < 0.05


def test_correction_changes_endpoints_and_epn_r_has_none() -> None:
    enc_batch = small_batch()
    epn = TrajectoryModule("epn").eval()
    with torch.no_grad():
        out = epn.network.head.endpoint_outputs(epn.network.encoder(enc_batch))
    assert not torch.allclose(out["g_hat"], out["g_bar"])
    epn_r = TrajectoryModule("epn_r").eval()
    assert epn_r.network.head.correction is None
    assert not any("correction" in name for name, _ in epn_r.named_parameters())
    assert any("correction" in name for name, _ in epn.named_parameters())
    with torch.no_grad():
        out_r = epn_r.network.head.endpoint_outputs(epn_r.network.encoder(enc_batch))
    assert torch.equal(out_r["g_hat"], out_r["g_bar"])


@pytest.mark.parametrize("detach", [False, True])
def test_correction_detach_stops_the_input_gradient_into_the_cvae(detach: bool) -> None:
    """The correction offset G_hat - G_bar depends on the CVAE only through its input E_end(G_bar):
    detached, that offset sends no gradient into D_latent; the forward values do not change."""
    batch = small_batch()
    torch.manual_seed(0)
    model = TrajectoryModule("epn", correction_detach=detach)
    scaled = model.network.scaled(batch)
    torch.manual_seed(1)
    out = model.network.head.endpoint_outputs(model.network.encoder(scaled), k=3)
    (out["g_hat"] - out["g_bar"]).pow(2).sum().backward()
    latent_grads = [p.grad for p in model.network.head.cvae.latent_decoder.parameters()]
    reached = any(g is not None and g.abs().sum() > 0 for g in latent_grads)
    assert reached is not detach
    assert all(
        p.grad is not None and p.grad.abs().sum() > 0 for p in model.network.head.correction.parameters()
    )
    torch.manual_seed(0)
    other = TrajectoryModule("epn", correction_detach=not detach)
    torch.manual_seed(1)
    with torch.no_grad():
        out_other = other.network.head.endpoint_outputs(other.network.encoder(scaled), k=3)
    assert torch.allclose(out["g_hat"].detach(), out_other["g_hat"])


def _with_speed_shift(batch: TrajectoryBatch) -> TrajectoryBatch:
    shifted = batch.select(torch.arange(batch.batch_size))
    shifted.hist_speed = shifted.hist_speed + 7.0
    shifted.nbr_speed = shifted.nbr_speed + 7.0
    return shifted


@pytest.mark.parametrize(("variant", "uses_speed"), [("pcs_lstm", False), ("pcs_lstm_v", True)])
def test_speed_input_switch(variant: str, uses_speed: bool) -> None:
    model = TrajectoryModule(variant).eval()
    batch = small_batch()
    with torch.no_grad():
        pred, probs = model(batch)
        pred_shift, probs_shift = model(_with_speed_shift(batch))
    assert torch.equal(pred, pred_shift) is not uses_speed
    assert torch.equal(probs, probs_shift) is not uses_speed


def test_epn_without_speed_switch_ignores_speed_under_fixed_seed() -> None:
    model = TrajectoryModule("epn", inputs={"speed": False, "accel": True, "plan": True}).eval()
    batch = small_batch()
    torch.manual_seed(5)
    pred, _ = model(batch)
    torch.manual_seed(5)
    pred_shift, _ = model(_with_speed_shift(batch))
    assert torch.equal(pred, pred_shift)


def test_constant_velocity_is_exact_on_a_straight_line() -> None:
    model = TrajectoryModule("constant_velocity").eval()
    batch = straight_line_batch()
    pred, _ = model(batch)
    assert (pred[:, 0] - batch.fut).abs().max().item() < 1e-5
    assert not model.trainable and model.configure_optimizers() is None


def test_maneuver_loss_uses_the_true_manoeuvre() -> None:
    model = TrajectoryModule(
        "pcs_lstm", net={**LEARNT_GAIN, "plan_conditioning": "paper"}
    )  # the plan as given
    batch = small_batch()
    loss, parts = model.compute_loss(batch)
    batch = model.network.scaled(batch)  # the loss is computed in the networks' units
    enc = model.network.encoder(batch)
    lat_logits, lon_logits = model.network.head.maneuver.classify(enc)
    ce_lat = -lat_logits.log_softmax(-1)[torch.arange(4), batch.lat_label].mean()
    ce_lon = -lon_logits.log_softmax(-1)[torch.arange(4), batch.lon_label].mean()
    all_modes = model.network.head.maneuver.decode_all(enc) + model.network.trajectory_prior(
        batch
    )  # (4, 6, 25, 2)
    teacher = all_modes[torch.arange(4), batch.lat_label * 2 + batch.lon_label]
    mse = (teacher - batch.fut).square().mean()
    assert torch.allclose(parts["lat_ce"], ce_lat) and torch.allclose(parts["lon_ce"], ce_lon)
    assert torch.allclose(parts["traj_mse"], mse, rtol=1e-4)
    assert torch.allclose(loss, mse + ce_lat + ce_lon, rtol=1e-4)


def test_batch_shape_mismatch_is_reported() -> None:
    model = TrajectoryModule("cs_lstm", history_steps=16)
    with pytest.raises(ValueError, match="history 15.*expects 16"):
        model(small_batch())


def test_lightning_moves_a_trajectory_batch() -> None:
    model = TrajectoryModule("cs_lstm")
    moved = model.transfer_batch_to_device(small_batch(), torch.device("cpu"), 0)
    assert isinstance(moved, TrajectoryBatch) and moved.nbr_cell.device.type == "cpu"
    assert torch.equal(moved.fut, small_batch().fut)


def _loader(batches: list[TrajectoryBatch]) -> DataLoader:
    return DataLoader(batches, batch_size=1, collate_fn=lambda x: x[0])


def _trainer(**kwargs) -> L.Trainer:
    defaults = {
        "accelerator": "cpu",
        "logger": False,
        "enable_checkpointing": False,
        "enable_progress_bar": False,
        "enable_model_summary": False,
    }
    return L.Trainer(**(defaults | kwargs))


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_fast_dev_run_fit_and_test(variant: str) -> None:
    model = TrajectoryModule(variant)
    train, evaluation = [small_batch(s) for s in range(2)], [straight_line_batch()]
    before = {name: p.detach().clone() for name, p in model.named_parameters()}
    trainer = _trainer(fast_dev_run=True)
    if model.trainable:
        trainer.fit(model, _loader(train), _loader(evaluation))
        assert trainer.callback_metrics["train/loss"].item() > 0
        assert any(not torch.equal(before[n], p) for n, p in model.named_parameters())
    values = TestPassValues()
    trainer = _trainer(fast_dev_run=True, callbacks=[values])
    (result,) = trainer.test(model, _loader(evaluation), verbose=False)
    assert not any(key.startswith("test/breakdown") for key in result)  # not logged (ddp_spawn)
    result = {**result, **values.values}
    assert result["test/samples"] == 4
    keys = {f"test/{m}_{h}s" for m in ("rmse", "ade", "fde") for h in range(1, 6)} | {
        "test/miss_rate",
        "test/loss",
    }
    assert keys <= set(result)
    assert result["test/breakdown/all/samples"] == 4
    if variant == "constant_velocity":
        assert result["test/fde_5s"] == pytest.approx(0.0, abs=1e-5)
        assert result["test/breakdown/all/lateral/fde_5s"] == pytest.approx(0.0, abs=1e-5)
        assert result["test/miss_rate"] == 0.0


def test_constant_velocity_fit_is_a_no_op() -> None:
    model = TrajectoryModule("constant_velocity")
    trainer = _trainer(fast_dev_run=True)
    trainer.fit(model, _loader([straight_line_batch()]))
    assert trainer.callback_metrics["train/loss"].item() == pytest.approx(0.0, abs=1e-8)


def test_predict_step_returns_ids() -> None:
    model = TrajectoryModule("pcs_lstm_vam")
    (out,) = _trainer().predict(model, _loader([small_batch()]))
    assert out["pred"].shape == (4, 6, 25, 2) and out["probs"].shape == (4, 6)
    assert torch.equal(out["target_id"], torch.arange(4)) and torch.equal(
        out["ego_id"], torch.arange(4) + 1000
    )


def test_checkpoint_keeps_variant_and_data_shape(tmp_path: Path) -> None:
    model = TrajectoryModule("epn_r", grid_rows=13, grid_cols=3, net={"latent_dim": 8})
    trainer = _trainer(max_steps=1, limit_val_batches=0)
    grid = GridConfig(kind="lane", rows=13, cols=3)
    trainer.fit(model, _loader([small_batch(grid=grid)]))
    path = tmp_path / "model.ckpt"
    trainer.save_checkpoint(path)
    loaded = TrajectoryModule.load_from_checkpoint(path).eval()
    assert loaded.variant == "epn_r" and loaded.hparams.grid_rows == 13 and loaded.hparams.grid_cols == 3
    assert loaded.hparams.net["latent_dim"] == 8 and loaded.hparams.net["decoder_hidden"] == 128
    model.eval()
    batch = small_batch(grid=grid)
    torch.manual_seed(1)
    expected, _ = model(batch)
    torch.manual_seed(1)
    assert torch.equal(loaded(batch)[0], expected)
    assert shape_differences(loaded.hparams, {"history_steps": 15, "grid_rows": 13}) == []
    assert shape_differences(loaded.hparams, {"grid_rows": 25, "grid_cols": 3}) == [
        "grid_rows: checkpoint 13, data 25"
    ]
    with pytest.raises(ValueError, match="unknown data-shape settings"):
        shape_differences(loaded.hparams, {"rows": 25})


def test_bad_settings_fail_early() -> None:
    with pytest.raises(ValueError, match="unknown model variant"):
        TrajectoryModule("epn_x")
    with pytest.raises(ValueError, match="model.selection"):
        TrajectoryModule("epn", selection="rmse")
    with pytest.raises(ValueError, match=r"unknown model.net settings \['decoder'\]"):
        TrajectoryModule("epn", net={"decoder": 3})


def test_model_configs_compose_and_instantiate() -> None:
    register_schemas()  # conf/model/_base.yaml's defaults name the schema (registered by hydra_app otherwise)
    names = sorted(p.stem for p in (CONF_DIR / "model").glob("*.yaml") if not p.stem.startswith("_"))
    assert names == sorted(VARIANTS)
    for name in names:
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            cfg = compose(overrides=[f"+model={name}"])
        with open_dict(cfg):
            grid = {"rows": 13, "cols": 3}
            cfg.data = {
                "preprocess": {"history_steps": 15, "future_steps": 25, "sample_rate_hz": 5.0, "grid": grid}
            }
        assert cfg.model.variant == name and cfg.model.k == 6 and cfg.model.sigma_t == 1.3
        model = instantiate(cfg.model)
        assert isinstance(model, TrajectoryModule) and model.variant == name
        assert model.hparams.grid_rows == 13 and model.hparams.net["encoder_hidden"] == 64


@pytest.mark.parametrize("variant", ["epn", "pcs_lstm_va"])
def test_cv_residual_decodes_deviations_from_constant_velocity(variant: str) -> None:
    """With a zero decoder output layer, every mode is exactly the prior: the constant-velocity
    trajectory with `residual_prior=constant_velocity`, the lane-keeping prior by default."""
    model = TrajectoryModule(variant, net={**LEARNT_GAIN, "residual_prior": "constant_velocity"}).eval()
    decoder = model.network.head  # its decoder (EPN) or manoeuvre decoder (PCS-LSTM)
    output_layers = [m for m in decoder.modules() if isinstance(m, torch.nn.Linear) and m.out_features == 2]
    for layer in output_layers:
        torch.nn.init.zeros_(layer.weight)
        torch.nn.init.zeros_(layer.bias)
    default = TrajectoryModule(variant, net=LEARNT_GAIN).eval()  # an untrained gain adds nothing
    default.load_state_dict(model.state_dict())  # the same zeroed layers, the default prior
    batch = small_batch()
    pred, _ = model(batch)  # (B, K, T, 2)
    step = batch.hist[:, -1] - batch.hist[:, -2]  # (B, 2)
    expected = step[:, None, :] * torch.arange(1, 26, dtype=torch.float32)[None, :, None]  # (B, T, 2)
    assert torch.allclose(pred, expected[:, None].expand_as(pred), atol=1e-4)
    lane_keeping = residual_prior("lane_keeping", 25, 5, lateral_decay_steps=6.0)(batch.hist)  # (B, 1, T, 2)
    pred_default, _ = default(batch)
    assert torch.allclose(pred_default, lane_keeping.expand_as(pred_default), atol=1e-4)
    plain = TrajectoryModule(variant, net={"cv_residual": False})
    assert plain.network.prior is None and model.network.prior is not None


@pytest.mark.parametrize("cv_residual", [True, False])
def test_cvae_sees_endpoints_from_the_constant_velocity_endpoint(cv_residual: bool) -> None:
    """On a straight line the true endpoint IS the constant-velocity endpoint: with cv_residual the
    posterior's E_end input is (0, 0) (only the deviation is encoded); without, the absolute endpoint.
    With D_latent's output layer zeroed, g_bar is the constant-velocity endpoint, resp. (0, 0)."""
    model = TrajectoryModule(
        "epn", net={"cv_residual": cv_residual, "residual_prior": "constant_velocity"}
    ).eval()
    seen: list[torch.Tensor] = []
    hook = model.network.head.cvae.end_encoder.register_forward_hook(
        lambda mod, args, out: seen.append(args[0])
    )
    batch = straight_line_batch()
    scaled = model.network.scaled(batch)
    with torch.no_grad():
        out = model.network.head.endpoint_outputs(
            model.network.encoder(scaled), scaled.fut[:, -1], prior=model.network.trajectory_prior(scaled)
        )
    hook.remove()
    expected = torch.zeros(4, 2) if cv_residual else scaled.fut[:, -1]
    assert torch.allclose(seen[0], expected, atol=1e-5)
    last = model.network.head.cvae.latent_decoder[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    with torch.no_grad():
        out = model.network.head.endpoint_outputs(
            model.network.encoder(scaled), prior=model.network.trajectory_prior(scaled)
        )
    origin = scaled.fut[:, -1] if cv_residual else torch.zeros(4, 2)
    assert torch.allclose(out["g_bar"], origin[:, None].expand(4, 6, 2), atol=1e-5)


def test_endpoint_loss_parts_and_the_first_stage_reconstruction() -> None:
    """EPN: total = traj + end + recon_weight * MSE(G, G_bar) + kl_weight * KL; EPN (R) has no
    separate reconstruction (its G_bar is G_hat); recon_weight=0 gives eqs. 29-30 as printed."""
    batch = small_batch()
    epn = TrajectoryModule("epn_paper", kl_weight=0.01, recon_weight=0.5)  # the plan as given
    torch.manual_seed(0)
    total, parts = epn.compute_loss(batch)
    assert set(parts) == {"traj_mse", "end_mse", "kl", "recon_mse"}
    expected = parts["traj_mse"] + parts["end_mse"] + 0.5 * parts["recon_mse"] + 0.01 * parts["kl"]
    assert torch.allclose(total, expected)
    torch.manual_seed(0)
    scaled = epn.network.scaled(batch)
    out = epn.network.head.endpoint_outputs(
        epn.network.encoder(scaled), scaled.fut[:, -1], prior=epn.network.trajectory_prior(scaled)
    )
    assert torch.allclose(parts["recon_mse"], ((out["g_bar"][:, 0] - scaled.fut[:, -1]) ** 2).mean())
    assert not torch.allclose(parts["recon_mse"], parts["end_mse"])
    _, parts_r = TrajectoryModule("epn_r", recon_weight=0.5).compute_loss(batch)
    assert set(parts_r) == {"traj_mse", "end_mse", "kl"}
    _, parts_printed = TrajectoryModule("epn", recon_weight=0.0).compute_loss(batch)
    assert "recon_mse" not in parts_printed


def test_set_sampling_changes_k_sigma_and_correction() -> None:
    """sigma_T = 0 puts every latent sample at z = 0 (identical endpoints); correction=False makes
    G_hat = G_bar but keeps the correction's weights, and correction=True applies them again;
    settings a variant lacks are refused by name."""
    batch = small_batch()
    epn = TrajectoryModule("epn").eval()
    keys = set(epn.state_dict())
    epn.set_sampling(k=4, sigma_t=0.0, correction=False)
    assert (epn.network.head.k, epn.num_modes, epn.network.head.sigma_t, epn.network.head.correction_on) == (
        4,
        4,
        0.0,
        False,
    )
    assert set(epn.state_dict()) == keys and any(key.startswith("network.head.correction.") for key in keys)
    with torch.no_grad():
        pred, probs = epn(batch)
        out = epn.network.head.endpoint_outputs(epn.network.encoder(epn.network.scaled(batch)))
    assert pred.shape == (batch.batch_size, 4, 25, 2) and probs is None
    assert torch.equal(pred, pred[:, :1].expand_as(pred))
    assert torch.equal(out["g_hat"], out["g_bar"])
    epn.set_sampling(correction=True)
    with torch.no_grad():
        out = epn.network.head.endpoint_outputs(epn.network.encoder(epn.network.scaled(batch)))
    assert not torch.equal(out["g_hat"], out["g_bar"])
    with pytest.raises(ValueError, match="'epn_r' has no correction stage"):
        TrajectoryModule("epn_r").set_sampling(correction=True)
    with pytest.raises(ValueError, match="k, sigma_t: only the CVAE"):
        TrajectoryModule("pcs_lstm").set_sampling(k=3, sigma_t=1.0)
    with pytest.raises(ValueError, match="config sampling.k: expected an integer >= 1"):
        epn.set_sampling(k=0)
    with pytest.raises(ValueError, match="config sampling.sigma_t: expected a latent std >= 0"):
        epn.set_sampling(sigma_t=-1.0)
    TrajectoryModule("constant_velocity").set_sampling()  # nothing asked, nothing to refuse
