"""The plan-sensitivity script's formulas (hand-computed values) and the model switches it studies."""

import math

import numpy as np
import pytest
import torch

from epn_lightning.analysis.plan_sensitivity import (
    Collected,
    collect,
    hold_lateral,
    input_reliance,
    predict_under_plans,
    rmse,
    summarise,
)
from epn_lightning.benchmarks.model import synthetic_batch
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.relations import FOLLOWER, LEADER, OTHER, SIDE
from epn_lightning.errors import ConfigValueError
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.plan.frames import plan_in_frame
from epn_lightning.models.priors import SmoothedVelocity, least_squares_step, residual_prior
from epn_lightning.models.variants import NetConfig
from epn_lightning.plans import braking_plan
from tests.net_settings import LEARNT_GAIN


class OneBatch:
    """A dataset of one hand-made batch: `collect` reads only its length and `__getitems__`."""

    def __init__(self, batch: TrajectoryBatch) -> None:
        self.batch = batch

    def __len__(self) -> int:
        return self.batch.batch_size

    def __getitems__(self, indices: list[int]) -> TrajectoryBatch:
        return self.batch.select(torch.tensor(indices))


def test_collect_groups_by_the_samples_relation_and_brakes_by_the_plans_rule() -> None:
    """Four targets, one per relation (batch.relation), samples 1 and 3 changing lanes. Each ego
    is at (0, 20) at t, recorded along +y at 4 m per 0.2 s step, told it is at 15 m/s: plans.py's
    brake (3 m/s^2) puts it 13.5 m down its path at 1 s, 37.5 m from 5 s on. The shift is the
    model's under that hand-computed plan, per chunk of 2 with the latent seed 7 + chunk start."""
    batch = synthetic_batch(4, 3, seed=6)
    k, tau = torch.arange(-14, 1, dtype=torch.float32), torch.arange(1, 26, dtype=torch.float32)
    batch.ego_hist = torch.stack([torch.zeros(15), 20.0 + 4.0 * k], -1).expand(4, 15, 2).clone()
    batch.plan = torch.stack([torch.zeros(25), 20.0 + 4.0 * tau], -1).expand(4, 25, 2).clone()
    batch.ego_speed = torch.full((4,), 15.0)
    batch.relation = torch.tensor([FOLLOWER, LEADER, SIDE, OTHER])
    batch.lat_label = torch.tensor([0, 1, 0, 2])
    t = tau / 5.0  # (Tf,) s
    ahead = torch.where(t < 5.0, 15.0 * t - 1.5 * t.square(), torch.tensor(37.5))  # (Tf,) m
    brake = torch.stack([torch.zeros(25), 20.0 + ahead], -1).expand(4, 25, 2)  # (B, Tf, 2)
    assert brake[0, 4, 1].item() == pytest.approx(33.5) and brake[0, 24, 1].item() == pytest.approx(57.5)
    model = TrajectoryModule("epn").eval()
    c = collect(model, OneBatch(batch), 5.0, batch_size=2, seed=7)
    expected = []
    for start in (0, 2):
        chunk = batch.select(torch.tensor([start, start + 1]))
        recorded, braked = predict_under_plans(model, chunk, [chunk.plan, brake[:2]], 7 + start)
        expected.append((braked[:, :, -1, 1] - recorded[:, :, -1, 1]).mean(dim=1))  # (2,)
    shift = torch.cat(expected).numpy()  # (B,)
    np.testing.assert_allclose(c.shift, shift, atol=1e-4)
    assert c.relation.tolist() == [FOLLOWER, LEADER, SIDE, OTHER]
    s = summarise(c)
    for i, name in enumerate(("follower", "leader", "side", "other")):
        assert s[name]["samples"] == 1 and s[name]["brake_shift"] == pytest.approx(float(shift[i]), abs=1e-4)
        assert s[name]["model_rmse"] == pytest.approx(float(np.linalg.norm(c.model_err[i])))
    assert s["lane_change"]["samples"] == 2
    assert s["lane_change"]["brake_shift"] == pytest.approx(float(shift[[1, 3]].mean()), abs=1e-4)
    assert s["all"]["brake_shift"] == pytest.approx(float(shift.mean()), abs=1e-4)


def test_braking_plan_from_a_position_and_a_step_follows_a_bent_path_and_stops_at_its_end() -> None:
    """plans.braking_plan as linear_probe calls it. Start (0, 0), path (3, 0), (3, 4), (3, 8);
    dt 1, v 4, a 2: s = 3, 4, 4 m -> (3, 0), (3, 1), (3, 1)."""
    start = torch.zeros(1, 1, 2)  # (B, 1, 2): the ego at t, as the last step of its history
    path = torch.tensor([[[3.0, 0.0], [3.0, 4.0], [3.0, 8.0]]])
    plan = braking_plan(start, path, torch.tensor([4.0]), 1.0, decel=2.0)
    assert torch.allclose(plan[0], torch.tensor([[3.0, 0.0], [3.0, 1.0], [3.0, 1.0]]), atol=1e-5)
    # 30 m/s, barely braking: s exceeds the path's 11 m, so the ego stays at its end
    far = braking_plan(start, path, torch.tensor([30.0]), 1.0, decel=0.1)
    assert torch.allclose(far[0, -1], torch.tensor([3.0, 8.0]), atol=1e-5)


def test_hold_lateral_keeps_x_and_extrapolates_y() -> None:
    hist = torch.stack([torch.linspace(-1.4, 0.0, 15), torch.linspace(-28.0, 0.0, 15)], dim=-1).unsqueeze(0)
    pred = hold_lateral(hist, 25)  # lateral 0.1 m per step, longitudinal 2 m per step
    assert torch.all(pred[..., 0] == 0)
    assert pred[0, -1, 1].item() == pytest.approx(50.0, abs=1e-4)


def test_summary_formulas_by_hand() -> None:
    """Two samples: errors (3, 4) and (0, 0); RMSE 2-D sqrt(25 / 2), lateral sqrt(9 / 2), lon sqrt(8)."""
    err = np.array([[3.0, 4.0], [0.0, 0.0]])
    c = Collected(
        err,
        err * 2,
        err,
        np.array([-12.0, -2.0]),
        np.array([1, 0]),
        np.array([FOLLOWER, LEADER]),
        np.array([1.0, -3.0]),
    )
    s = summarise(c)
    assert s["all"]["mode_mean_lat"] == pytest.approx(math.sqrt(5.0))
    assert s["all"]["model_rmse"] == pytest.approx(math.sqrt(12.5))
    assert s["all"]["model_lat"] == pytest.approx(math.sqrt(4.5))
    assert s["all"]["model_lon"] == pytest.approx(math.sqrt(8.0))
    assert s["all"]["cv_rmse"] == pytest.approx(2 * math.sqrt(12.5))
    assert s["all"]["brake_shift"] == pytest.approx(-7.0)
    assert s["lane_change"]["samples"] == 1 and s["lane_change"]["model_rmse"] == pytest.approx(5.0)
    assert s["follower"]["brake_shift"] == -12.0 and s["leader"]["brake_shift"] == -2.0
    assert s["side"]["samples"] == 0 and math.isnan(s["side"]["model_rmse"])
    assert math.isnan(rmse(np.zeros(0)))


def test_predict_under_plans_matches_forward_and_no_plan_is_inert() -> None:
    batch = synthetic_batch(8, 3, seed=1)
    model = TrajectoryModule("epn", net=LEARNT_GAIN).eval()
    torch.nn.init.constant_(model.network.plan.gain.gains[-1].bias, 0.5)  # zero at the start
    torch.manual_seed(5)
    expected, _ = model(batch)
    recorded, stopped = predict_under_plans(
        model, batch, [batch.plan, batch.plan[:, :1].expand_as(batch.plan)], 5
    )
    assert torch.allclose(recorded, expected, atol=1e-5)
    assert not torch.allclose(recorded, stopped)
    blind = TrajectoryModule("epn_no_plan").eval()
    a, b = predict_under_plans(blind, batch, [batch.plan, batch.plan * 0], 5)
    assert torch.equal(a, b)


# ---- the model switches -------------------------------------------------------------------


def test_least_squares_step_by_hand() -> None:
    """x 0, 1, 0, 1, 0 -> slope 0; y 0, 1, 2, 3, 4 -> 1; two points -> the last step."""
    hist = torch.tensor([[[0.0, 0.0], [1.0, 1.0], [0.0, 2.0], [1.0, 3.0], [0.0, 4.0]]])
    assert torch.allclose(least_squares_step(hist, 5), torch.tensor([[0.0, 1.0]]))
    assert torch.allclose(least_squares_step(hist, 2), torch.tensor([[-1.0, 1.0]]))


def test_lane_keeping_prior_holds_lateral() -> None:
    hist = torch.tensor([[[0.0, 0.0], [1.0, 1.0], [0.0, 2.0], [1.0, 3.0], [0.5, 4.0]]])
    pred = residual_prior("lane_keeping", 3, 5)(hist)  # (1, 1, 3, 2)
    assert torch.allclose(pred[0, 0, :, 0], torch.full((3,), 0.5))
    smoothed = SmoothedVelocity(3, 5)(hist)
    assert not torch.allclose(smoothed[0, 0, :, 0], torch.full((3,), 0.5))
    with pytest.raises(ValueError, match="residual_prior"):
        NetConfig.from_dict({"residual_prior": "hold"})


def test_axis_weighted_mse_by_hand() -> None:
    """Weights (3, 1), errors (1, 2): (3 * 1 + 1 * 4) / 2 = 3.5; (1, 1) = MSE (1 + 4) / 2."""
    pred, target = torch.tensor([[1.0, 2.0]]), torch.zeros(1, 2)
    assert TrajectoryModule("epn", loss_axis_weights=[3.0, 1.0]).network.head.axis_mse(
        pred, target
    ).item() == pytest.approx(3.5)
    assert TrajectoryModule("epn").network.head.axis_mse(pred, target).item() == pytest.approx(2.5)
    with pytest.raises(ValueError, match="loss_axis_weights"):
        TrajectoryModule("epn", loss_axis_weights=[1.0])


def test_plan_frames_by_hand() -> None:
    """Ego at (1, 10) at t, 5 m per step, the target's prior at 4 m per step: the target frame is
    the plan itself; the residual frame the gap to the prior, growing from 11 m by 1 m per step."""
    steps = torch.arange(1, 26, dtype=torch.float32).view(1, 25, 1)
    plan = torch.tensor([1.0, 10.0]) + steps * torch.tensor([0.0, 5.0])  # (1, 25, 2)
    prior = (steps * torch.tensor([0.0, 4.0])).unsqueeze(1)  # (1, 1, 25, 2) the target's extrapolation
    assert torch.equal(plan_in_frame("target", plan, prior), plan)
    gap = plan_in_frame("residual", plan, prior)
    assert torch.allclose(gap, torch.tensor([1.0, 10.0]) + steps * torch.tensor([0.0, 1.0]))
    with pytest.raises(ConfigValueError, match="model.net.plan_frame"):
        TrajectoryModule("epn", net={"plan_frame": "ego"})  # a frame since removed


def test_switches_keep_the_state_dict_keys_and_train() -> None:
    plain = TrajectoryModule("epn")
    switched = TrajectoryModule(
        "epn",
        net={"plan_frame": "residual", "residual_prior": "lane_keeping"},
        kl_weight=1.0,
        loss_axis_weights=[9.0, 1.0],
    )
    assert plain.state_dict().keys() == switched.state_dict().keys()
    loss, parts = switched.compute_loss(synthetic_batch(8, 3, seed=2))
    assert torch.isfinite(loss) and set(parts) == {"traj_mse", "end_mse", "kl", "recon_mse"}
    loss.backward()


def test_paired_rows_by_hand() -> None:
    """Follower RMSE 4, 6 -> 3, 3: differences -1, -3, mean -2, relative (-25 % - 50 %) / 2."""
    from epn_lightning.analysis.plan_compare import paired_rows

    def result(rmse_value: float) -> dict:
        return {
            "groups": {
                "follower": {"model_rmse": rmse_value, "model_lat": 1.0, "model_lon": 1.0, "brake_shift": 0.0}
            }
        }

    rows = paired_rows([result(4.0), result(6.0)], [result(3.0), result(3.0)], ["follower"])
    first = rows[0]
    assert first[:4] == ["follower", "model_rmse", "5.00", "3.00"]
    assert first[4].startswith("-2.00 [") and first[5] == "-37.5 %" and first[6] == "2 of 2"
    assert rows[3][1] == "brake_shift" and rows[3][5] == "–"
    with pytest.raises(ValueError):
        paired_rows([result(1.0)], [result(1.0)], ["follower"])


def test_list_config_weights_are_stored_as_a_plain_list(tmp_path) -> None:
    """Hydra passes loss_axis_weights as a ListConfig and baseline as a DictConfig; checkpoints
    must still load with weights_only."""
    from omegaconf import OmegaConf

    model = TrajectoryModule(
        "epn",
        loss_axis_weights=OmegaConf.create([2.0, 1.0]),
        baseline=OmegaConf.create({"fit_window_s": 1.0, "idm": {"min_gap_m": 2.0}}),
    )
    assert type(model.hparams.loss_axis_weights) is list
    assert type(model.hparams.baseline) is dict and type(model.hparams.baseline["idm"]) is dict
    path = tmp_path / "m.ckpt"
    torch.save({"hyper_parameters": dict(model.hparams), "state_dict": model.state_dict()}, path)
    torch.load(path, weights_only=True)


def test_input_reliance_is_zero_for_the_identity_and_blind_to_a_missing_plan() -> None:
    batch = synthetic_batch(8, 3, seed=3)
    model = TrajectoryModule("epn").eval()
    same = input_reliance(model, batch, perm=torch.arange(8))
    assert same["nei"] == same["plan"] == same["dyn"] == 0.0 and same["spread"] > 0
    moved = input_reliance(model, batch, perm=torch.arange(8).flip(0))
    assert moved["nei"] > 0 and moved["plan"] > 0 and moved["dyn"] > 0
    blind = input_reliance(TrajectoryModule("epn_no_plan").eval(), batch, perm=torch.arange(8).flip(0))
    assert blind["plan"] == 0.0


def test_grid_direct_adds_the_plan_state_to_enc_and_no_parameters() -> None:
    batch = synthetic_batch(8, 3, seed=4)
    plain = TrajectoryModule("epn_paper")  # every target reads the plan as given
    direct = TrajectoryModule("epn_paper", net={"plan_fusion": "grid_direct"})
    assert plain.state_dict().keys() == direct.state_dict().keys()
    context = direct.network.encode(batch)
    enc = direct.network.condition(context).enc
    assert enc.shape[1] == plain.network.condition(plain.network.encode(batch)).enc.shape[1] + 64
    state = direct.network.encoder.plan(context.scaled.plan)
    dyn = context.targets.enc_dyn
    assert torch.allclose(enc[:, -32 - 64 : -32], state) and torch.allclose(enc[:, -32:], dyn)
    assert input_reliance(direct.eval(), batch, perm=torch.arange(8).flip(0))["plan"] > 0
    no_plan = TrajectoryModule("epn_no_plan", net={"plan_fusion": "grid_direct"})
    assert (
        no_plan.network.condition(no_plan.network.encode(batch)).enc.shape[1]
        == no_plan.network.encoder.out_features
    )


def test_linear_probe_recovers_a_planted_dependence() -> None:
    """y = 0.5 * plan deviation exactly: residual 0 with the plan, shift 0.5 * (brake - recorded)."""
    from epn_lightning.analysis.linear_probe import fit_and_evaluate, speed_deviation

    assert speed_deviation(np.array([10.0]), np.array([130.0]), np.array([25.0]), 5.0).tolist() == [-5.0]
    rng = np.random.default_rng(0)
    n = 200
    hist = np.concatenate([rng.normal(size=(n, 3)), np.ones((n, 1))], axis=1)
    plan = rng.normal(size=(n, 2))
    data = {
        "relation": np.zeros(n, np.int8),
        "y": 0.5 * plan[:, 0],
        "hist": hist,
        "plan": plan,
        "brake": plan - 10.0,
    }
    r = fit_and_evaluate(data, data)["follower"]
    assert r["with_plan"] == pytest.approx(0.0, abs=1e-9)
    assert r["histories"] > 0.3 and r["brake_shift"] == pytest.approx(-5.0)


def test_lateral_rules_by_hand() -> None:
    """Two targets drifting 0.1 m per step sideways. Sample 0's future follows the 1 s damped
    rule exactly, sample 1 (a lane change) keeps drifting for the whole horizon: the 1 s row has
    no error on sample 0, lane keeping errs by the whole displacement, constant velocity by none
    on sample 1."""
    from epn_lightning.analysis.lateral_rules import rule_table
    from epn_lightning.models.priors import damped_lateral

    k = torch.arange(-14, 1, dtype=torch.float32)  # (Th,)
    hist = torch.stack([0.1 * k, 2.0 * k], dim=-1).expand(2, 15, 2).clone()  # (2, Th, 2), x_t = 0
    damped = damped_lateral(torch.tensor([0.1]), 25, 5.0)[0]  # (Tf,) tau = 1 s at 5 Hz
    fut = torch.stack([damped, 0.1 * torch.arange(1, 26, dtype=torch.float32)])  # (2, Tf)
    rows = {r["rule"]: r for r in rule_table(hist, fut, torch.tensor([False, True]), [0.0, 1.0], 5.0, 5)}
    one_s, keep, cv = (
        rows["tau = 1 s"],
        rows["tau = 0 s (lane keeping)"],
        rows["constant velocity (last step)"],
    )
    assert one_s["last"] == pytest.approx(abs(2.5 - float(damped[-1])) / math.sqrt(2), rel=1e-5)
    assert one_s["last_lane_change"] == pytest.approx(2.5 - float(damped[-1]), rel=1e-5)
    assert keep["last_lane_change"] == pytest.approx(2.5, rel=1e-5)
    assert cv["last_lane_change"] == pytest.approx(0.0, abs=1e-5)
    assert cv["last"] == pytest.approx(abs(2.5 - float(damped[-1])) / math.sqrt(2), rel=1e-5)


@pytest.mark.parametrize("module", ["lateral_rules", "linear_probe", "plan_sensitivity"])
def test_an_unknown_data_preset_is_one_usage_error(module: str, capsys: pytest.CaptureFixture[str]) -> None:
    """--data names a conf/data preset; anything else is refused by argparse (exit 2) with the
    presets listed, before Hydra is asked for it (it answered with a traceback)."""
    import importlib

    main = importlib.import_module(f"epn_lightning.analysis.{module}").main
    with pytest.raises(SystemExit) as exit_info:
        main(["--data", "nosuch"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nosuch'" in err and "'highd_interaction'" in err and "'ngsim'" in err


def test_plan_frame_ego_deviation_is_the_deviation_from_constant_velocity() -> None:
    """An ego at 5 m per step: zeros. One that brakes by 0.5 m per step per step from its first
    step (5, 4.5, 4, ...): 0, 0, -0.5, -1.5, -3 (the sum of the lost metres), laterally 0."""
    steps = torch.arange(0, 25, dtype=torch.float32)
    keeping = torch.stack([torch.full((25,), 1.0), 10.0 + 5.0 * steps], dim=-1).unsqueeze(0)  # (1, 25, 2)
    torch.testing.assert_close(
        plan_in_frame("ego_deviation", keeping, torch.zeros(1, 1, 25, 2)), torch.zeros(1, 25, 2)
    )
    gaps = torch.cat([torch.zeros(1), (5.0 - 0.5 * steps[:-1]).clamp(min=0)])  # (25,) metres of step h
    braking = torch.stack([torch.full((25,), 1.0), 10.0 + gaps.cumsum(0)], dim=-1).unsqueeze(0)
    out = plan_in_frame("ego_deviation", braking, torch.zeros(1, 1, 25, 2))
    torch.testing.assert_close(out[0, :5, 1], torch.tensor([0.0, 0.0, -0.5, -1.5, -3.0]))
    assert torch.all(out[..., 0] == 0.0)
