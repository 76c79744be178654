"""Scene-level prediction (epn_lightning.predict) against the dataset path and by hand."""

from dataclasses import fields
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from torch.utils.data import DataLoader

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.datamodule import HighDDataModule, bundled_root
from epn_lightning.data.dataset import collate_batch
from epn_lightning.data.highd import read_highd
from epn_lightning.data.relations import FOLLOWER
from epn_lightning.errors import ConfigValueError, InputFileError
from epn_lightning.models import TrajectoryModule
from epn_lightning.models.net import tile_plans
from epn_lightning.models.plan.causal import REACTION_GATE_M, reacts_to_plan
from epn_lightning.predict import (
    PREDICTION_COLUMNS,
    Predictor,
    Scene,
    SceneError,
    pick_scene,
    scene_plans,
)
from tests.net_settings import LEARNT_GAIN
from tests.run_helpers import one_step_trainer


@pytest.fixture(scope="module")
def highd(shared_cache_dir: Path) -> HighDDataModule:
    dm = HighDDataModule(cache_dir=str(shared_cache_dir))
    dm.setup()
    return dm


@pytest.fixture(scope="module")
def scene(highd: HighDDataModule) -> Scene:
    """The auto-picked test scene, built from the raw recording through build_arrays."""
    name, frame, ego = pick_scene(highd.arrays, "test")
    (recording,) = [r for r in read_highd(bundled_root("highd")) if r.name == name]
    return Scene.from_recording(recording, frame, ego, highd.preprocess)


def dataset_samples(dm: HighDDataModule, scene: Scene) -> TrajectoryBatch:
    """The test split's samples of the scene's (recording, ego, frame), as the dataloader gives them."""
    dataset = dm.datasets["test"]
    a = dataset.arrays
    ids = dataset.sample_ids
    ego_rows = a["smp_ego"][ids]
    rec = dm.recording_names.index(scene.recording)
    hit = (
        (a["row_vehicle"][ego_rows] == scene.ego_id)
        & (a["row_frame"][ego_rows] == scene.frame)
        & (a["row_recording"][ego_rows] == rec)
    )
    return dataset.__getitems__(np.flatnonzero(hit).tolist())


def eval_module(variant: str, **kwargs) -> TrajectoryModule:
    """A freshly initialised module in eval mode; a plan gain gets random weights (it starts at 0)."""
    torch.manual_seed(0)
    module = TrajectoryModule(variant, **kwargs).eval()
    if module.network.plan is not None and module.network.plan.gain is not None:
        with torch.no_grad():
            module.network.plan.gain.gains[-1].weight.normal_(0.0, 0.1)
    return module


def test_scene_equals_the_dataset_samples(highd: HighDDataModule, scene: Scene) -> None:
    batch = dataset_samples(highd, scene)
    assert scene.split == "test" and scene.num_targets == batch.batch_size >= 3
    for f in fields(batch):
        if f.name != "recording":  # the index of the recording among the data's recordings
            assert torch.equal(getattr(scene.batch, f.name), getattr(batch, f.name)), f.name
    torch.testing.assert_close(scene.ego_future - scene.origin[0], scene.batch.plan[0].double())
    torch.testing.assert_close(scene.ego_hist.float() - scene.origin[0].float(), batch.ego_hist[0])


PLAN_SWITCHES = {  # the plan switches: the plan in another frame, and also fused directly
    "plan_frame": "residual",
    "plan_fusion": "grid_direct",
    "residual_prior": "lane_keeping",
}


@pytest.mark.parametrize(
    ("variant", "net"),
    [
        ("epn", None),
        ("epn_r", None),
        ("pcs_lstm_vam", None),
        ("constant_velocity", None),
        ("plan_following", None),
        ("epn", PLAN_SWITCHES),
        ("pcs_lstm_va", {"plan_frame": "ego_deviation", "plan_fusion": "grid_direct"}),
        ("epn", {**LEARNT_GAIN, "plan_frame": "ego_deviation"}),
        ("epn", {**LEARNT_GAIN, "plan_conditioning": "causal"}),
    ],
)
def test_recorded_plan_equals_the_ordinary_forward(
    highd: HighDDataModule, scene: Scene, variant: str, net: dict | None
) -> None:
    """plans = the ego's recorded future, same latent draws (seed): the module's forward on the
    dataset's samples, to 1e-5 m; also with the plan in another frame and fused directly."""
    module = eval_module(variant, net=net)
    batch = dataset_samples(highd, scene)
    torch.manual_seed(11)
    with torch.no_grad():
        expected, expected_probs = module(batch)  # (U, K, Tf, 2)
    plans = scene_plans(scene, ["recorded"])
    out = Predictor(module).predict(scene, plans, seed=11)
    assert out.trajectories.shape == (1, batch.batch_size, *expected.shape[1:])
    relative = out.trajectories[0] - scene.origin.view(-1, 1, 1, 2)  # (U, K, Tf, 2)
    torch.testing.assert_close(relative, expected.double(), atol=1e-5, rtol=0)
    if expected_probs is None:
        assert out.probs is None
    else:
        torch.testing.assert_close(out.probs[0], expected_probs, atol=1e-6, rtol=0)
    assert out.target_ids == batch.target_id.tolist() and out.protocol == module.protocol


@pytest.mark.parametrize(
    "net",
    [
        None,
        {"residual_prior": "newell"},
        LEARNT_GAIN,
        {**LEARNT_GAIN, "plan_conditioning": "causal"},
    ],
)
def test_plans_share_the_latent_draws_and_equal_the_naive_path(scene: Scene, net: dict | None) -> None:
    """P plans at once: plan p's trajectories equal plan p alone (same seed), and equal the
    ordinary forward on the P x U tiled samples given the same z; also with a prior that reads
    the plan (it is recomputed per plan) or a gain on it."""
    module = eval_module("epn", net=net)
    if (
        net is not None and "residual_prior" in net
    ):  # the newell prior differs between plans only for followers
        assert int((scene.batch.relation == FOLLOWER).sum()) >= 1, "the scene needs a follower"
    predictor = Predictor(module)
    names = ["brake", "accelerate", "left"]
    plans = scene_plans(scene, names)
    together = predictor.predict(scene, plans, seed=5)
    u = scene.num_targets
    assert together.trajectories.shape == (3, u, 6, 25, 2) and together.plan_names == names
    for p, name in enumerate(names):
        alone = predictor.predict(scene, {name: plans[name]}, seed=5)
        torch.testing.assert_close(together.trajectories[p], alone.trajectories[0], atol=1e-4, rtol=1e-6)
    rel = torch.as_tensor(np.stack(list(plans.values()))).unsqueeze(1) - scene.origin.view(1, -1, 1, 2)
    tiled = tile_plans(scene.batch, rel.float())  # (3U) samples
    z = predictor.latent_samples(u, seed=5).repeat(3, 1, 1)  # (3U, K, L)
    with torch.no_grad():
        inputs = module.network.condition(module.network.encode(tiled))  # the ordinary forward's
        naive = module.network.head.endpoint_outputs(inputs.enc, prior=inputs.prior, z=z)["pred"]
    naive = naive * module.net_config.position_scale_m + scene.origin.repeat(3, 1).view(-1, 1, 1, 2)
    torch.testing.assert_close(
        together.trajectories.reshape(naive.shape), naive.double(), atol=1e-4, rtol=1e-6
    )


def test_plans_change_predictions_only_for_plan_using_models(scene: Scene) -> None:
    plans = scene_plans(scene, ["brake", "accelerate"])
    moved = Predictor(eval_module("epn_paper")).predict(scene, plans, seed=1).trajectories
    assert float((moved[0] - moved[1]).abs().max()) > 1e-3
    for variant in ("epn_no_plan", "constant_velocity"):
        same = Predictor(eval_module(variant)).predict(scene, plans, seed=1).trajectories
        assert torch.equal(same[0], same[1]), variant


def test_causal_conditioning_moves_only_the_targets_that_can_react(scene: Scene) -> None:
    """plan_conditioning=causal: a target that cannot react to the plans (causal.reacts_to_plan)
    gets the same trajectories under every plan (exactly, same draws); one that can, moves. The
    plans are moved sideways onto the scene's follower, so that it lies in their lane."""
    module = eval_module("epn", net={**LEARNT_GAIN, "plan_gain": True, "plan_conditioning": "causal"})
    follower = int(torch.nonzero(scene.batch.relation == FOLLOWER)[0])
    aside = float(scene.batch.ego_hist[follower, -1, 0])
    plans = {
        name: plan - np.array([aside, 0.0])
        for name, plan in scene_plans(scene, ["brake", "accelerate"]).items()
    }
    moved = Predictor(module).predict(scene, plans, seed=3).trajectories  # (2, U, K, Tf, 2)
    rel = torch.as_tensor(np.stack(list(plans.values()))).unsqueeze(1) - scene.origin.view(1, -1, 1, 2)
    reacts = [reacts_to_plan(rel[p].float(), scene.batch.ego_hist, REACTION_GATE_M) for p in range(2)]
    can = reacts[0] | reacts[1]  # (U,)
    assert bool(can[follower]) and bool((~can).any())
    torch.testing.assert_close(moved[0][~can], moved[1][~can], atol=0, rtol=0)
    assert float((moved[0][follower] - moved[1][follower]).abs().amax()) > 1e-3


def test_causal_prediction_decodes_a_target_once_per_plan_it_can_tell_apart() -> None:
    """Under causal conditioning (the default) the what-if path decodes a target that cannot react
    to the plans once, not once per plan: in the benchmark scene 3 of 8 targets react to the 16
    plans, so 3 x 16 + 5 rows are decoded instead of 128, with the outputs of decoding all 128."""
    from epn_lightning.benchmarks.whatif import candidate_plans, synthetic_scene

    module = eval_module("epn", net={**LEARNT_GAIN, "plan_gain": True})
    network = module.network
    scene = synthetic_scene()
    plans = candidate_plans(scene, 16)
    rel = plans.float().unsqueeze(1) - scene.origin.float().view(1, -1, 1, 2)  # (P, U, Tf, 2)
    reacts = torch.stack([reacts_to_plan(p, scene.batch.ego_hist, REACTION_GATE_M) for p in rel])  # (P, U)
    reacting = reacts.any(dim=0)  # (U,)
    assert bool(reacts[:, reacting].all()) and int(reacting.sum()) == 3
    z = Predictor(module).latent_samples(scene.num_targets, seed=2)
    with torch.no_grad():
        context = network.encode(scene.batch, distinct=True)
        kept, inverse = network.distinct_rows(context, rel)
        decoded: list[int] = []
        predict = network.head.predict
        network.head.predict = lambda inputs, z=None: decoded.append(inputs.enc.shape[0]) or predict(
            inputs, z=z
        )
        fast, fast_probs = network.predict(context, rel, z, distinct_plans=True)
        full, full_probs = network.predict(context, rel, z)
    assert kept.numel() == 3 * 16 + 5 and decoded == [53, 128]
    assert torch.equal(inverse.view(16, 8)[:, ~reacting], inverse.view(16, 8)[:1, ~reacting].expand(16, -1))
    torch.testing.assert_close(fast, full, atol=1e-5, rtol=1e-6)
    torch.testing.assert_close(fast_probs, full_probs, atol=1e-6, rtol=1e-6)
    paper = eval_module("epn_paper").network
    assert paper.distinct_rows(paper.encode(scene.batch, distinct=True), rel) is None  # every row its own
    assert network.distinct_rows(context, rel[:1]) is None


def test_a_plan_following_prior_needs_the_plan_input() -> None:
    """EPN (no plan) must not see the plan through its prior."""
    with pytest.raises(
        ConfigValueError, match="model.net.residual_prior: expected a prior that does not read"
    ):
        TrajectoryModule("epn_no_plan", net={"residual_prior": "newell"})


def test_shapes_k_probs_and_frame(scene: Scene) -> None:
    u = scene.num_targets
    plans = scene_plans(scene, ["constant_velocity", "brake", "accelerate", "left", "right"])
    out = Predictor(eval_module("epn_r")).predict(scene, plans, k=3, seed=0)
    assert out.trajectories.shape == (5, u, 3, 25, 2) and out.probs is None
    one = Predictor(eval_module("pcs_lstm")).predict(scene, {"brake": plans["brake"]})
    assert one.trajectories.shape == (1, u, 6, 25, 2) and one.probs.shape == (1, u, 6)
    torch.testing.assert_close(one.probs.sum(-1), torch.ones(1, u))
    table = one.to_frame()
    assert list(table.columns) == list(PREDICTION_COLUMNS) and len(table) == u * 6 * 25
    row = table.iloc[6 * 25 + 2 * 25 + 24]  # target 1, mode 2, step 25
    assert row["target_id"] == scene.target_ids[1] and row["mode"] == 2 and row["step"] == 25
    assert row["t_s"] == pytest.approx(5.0) and row["prob"] == pytest.approx(float(one.probs[0, 1, 2]))
    assert (row["x_m"], row["y_m"]) == pytest.approx(tuple(one.trajectories[0, 1, 2, 24].tolist()))
    assert out.to_frame()["prob"].isna().all()


def test_predictions_are_ordinary_tensors_a_caller_may_write(scene: Scene) -> None:
    """The network runs under inference mode, but what `predict` returns is ordinary tensors:
    written in place and used with autograd after the call without an error."""
    out = Predictor(eval_module("pcs_lstm")).predict(scene, scene_plans(scene, ["brake"]))
    for tensor in (out.trajectories, out.probs):
        assert not tensor.is_inference()
        before = tensor.clone()
        tensor.add_(1.0)
        torch.testing.assert_close(tensor - 1.0, before)
    weight = torch.ones((), dtype=out.trajectories.dtype, requires_grad=True)
    (out.trajectories * weight).sum().backward()
    assert float(weight.grad) == pytest.approx(float(out.trajectories.sum()))


def test_seed_reproduces_and_differs(scene: Scene) -> None:
    predictor = Predictor(eval_module("epn"))
    plan = scene_plans(scene, ["brake"])
    a, b, c = (predictor.predict(scene, plan, seed=s).trajectories for s in (3, 3, 4))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_bad_queries_are_clear_errors(scene: Scene) -> None:
    epn = Predictor(eval_module("epn"))
    with pytest.raises(ValueError, match=r"plans must be \(P, 25, 2\)"):
        epn.predict(scene, np.zeros((2, 10, 2)))
    with pytest.raises(ValueError, match="NaN"):
        epn.predict(scene, np.full((1, 25, 2), np.nan))
    with pytest.raises(ValueError, match="only the CVAE"):
        Predictor(eval_module("pcs_lstm")).predict(scene, np.zeros((1, 25, 2)), k=3)
    with pytest.raises(ValueError, match="grid_rows: model 13, scene 25"):
        Predictor(eval_module("epn", grid_rows=13, grid_cols=3)).predict(scene, np.zeros((1, 25, 2)))


def test_plan_leaving_the_road_warns(scene: Scene) -> None:
    far = scene_plans(scene, ["constant_velocity"])["constant_velocity"] + np.array([50.0, 0.0])
    with pytest.warns(UserWarning, match="leaves the road"):
        Predictor(eval_module("constant_velocity")).predict(scene, {"far": far})


def test_unknown_recording_frame_ego_list_what_exists(highd: HighDDataModule, scene: Scene) -> None:
    a = highd.arrays
    with pytest.raises(
        SceneError, match=r"unknown recording 'nope'; the data has \['01_upper', '01_lower'\]"
    ):
        Scene.from_arrays(a, "nope", scene.frame, scene.ego_id)
    with pytest.raises(SceneError, match=r"no vehicle 999999 in recording .* nearby ids: \["):
        Scene.from_arrays(a, scene.recording, scene.frame, 999999)
    rows = np.flatnonzero(
        (a["row_vehicle"] == scene.ego_id)
        & (a["row_recording"] == highd.recording_names.index(scene.recording))
    )
    first, last = int(a["row_frame"][rows].min()), int(a["row_frame"][rows].max())
    with pytest.raises(SceneError, match=f"observed at the sample rate in frames {first}..{last}"):
        Scene.from_arrays(a, scene.recording, scene.frame + 1, scene.ego_id)
    with pytest.raises(SceneError, match="has no targets at frame"):
        Scene.from_arrays(a, scene.recording, last, scene.ego_id)  # no future left


def straight_tracks() -> pd.DataFrame:
    """Three cars at 20 m/s along +y for 4 s at 5 Hz: ego (1) in lane 2 at x = 5.4, a car (2)
    20 m ahead in lane 2, a car (3) 10 m behind in lane 1 at x = 1.8."""
    frames = np.arange(0, 21)
    rows = []
    for vid, x, y0, lane in ((1, 5.4, 0.0, 2), (2, 5.4, 20.0, 2), (3, 1.8, -10.0, 1)):
        for f in frames:
            rows.append(
                {
                    "vehicle_id": vid,
                    "frame": f,
                    "x": x,
                    "y": y0 + 4.0 * f,
                    "speed": 20.0,
                    "accel": 0.0,
                    "lane": lane,
                }
            )
    return pd.DataFrame(rows)


def test_scene_from_a_track_table_by_hand() -> None:
    scene = Scene.from_tracks(straight_tracks(), ego=1)
    assert scene.frame == 20 and scene.ego_future is None and scene.split is None
    assert scene.target_ids == [3, 2]  # nearest first: 10 m behind, then 20 m ahead
    torch.testing.assert_close(scene.origin, torch.tensor([[1.8, 70.0], [5.4, 100.0]], dtype=torch.float64))
    steps = torch.arange(-14, 1, dtype=torch.float32) * 4.0
    torch.testing.assert_close(scene.batch.hist[1], torch.stack([torch.zeros(15), steps], -1))
    torch.testing.assert_close(scene.ego_hist[-1], torch.tensor([5.4, 80.0], dtype=torch.float64))
    assert scene.ego_speed == pytest.approx(20.0)
    with pytest.raises(ValueError, match="needs the ego's recorded future"):
        scene_plans(scene, ["recorded"])
    brake = scene_plans(scene, ["brake"])["brake"]  # straight along +y without a recorded future
    assert brake[4].tolist() == pytest.approx([5.4, 80.0 + 20.0 - 1.5])
    out = Predictor(eval_module("constant_velocity")).predict(scene, {"brake": brake})
    torch.testing.assert_close(out.trajectories[0, 1, 0, 4], torch.tensor([5.4, 120.0], dtype=torch.float64))


def test_track_table_errors() -> None:
    table = straight_tracks()
    with pytest.raises(SceneError, match=r"lacks columns \['lane'\]"):
        Scene.from_tracks(table.drop(columns="lane"), ego=1)
    with pytest.raises(SceneError, match=r"no vehicle 7 in the track table; nearby ids: \[1, 2, 3\]"):
        Scene.from_tracks(table, ego=7)
    with pytest.raises(SceneError, match="no row at frame 40"):
        Scene.from_tracks(table, ego=1, frame=40)


def test_from_checkpoint(tmp_path: Path, scene: Scene) -> None:
    module = TrajectoryModule("epn")
    trainer = one_step_trainer()
    trainer.fit(module, DataLoader([scene.batch], batch_size=None, collate_fn=collate_batch))
    path = tmp_path / "epn.ckpt"
    trainer.save_checkpoint(path)
    plan = scene_plans(scene, ["brake"])
    loaded = Predictor.from_checkpoint(path).predict(scene, plan, seed=2)
    torch.testing.assert_close(
        loaded.trajectories, Predictor(module).predict(scene, plan, seed=2).trajectories
    )
    with pytest.raises(
        InputFileError, match=r"missing\.ckpt: expected a checkpoint file, found no such file"
    ):
        Predictor.from_checkpoint(tmp_path / "missing.ckpt")


def test_bf16_precision_is_close_and_a_bad_precision_is_refused(scene: Scene) -> None:
    """bf16-mixed autocasts the matrix products: near the float32 answer (the untrained model's
    trajectories differ by centimetres), not equal; an unknown precision is a ValueError."""
    module = eval_module("epn")
    plans = scene_plans(scene, ["recorded", "brake"])
    exact = Predictor(module).predict(scene, plans, seed=3).trajectories
    low = Predictor(module, precision="bf16-mixed").predict(scene, plans, seed=3).trajectories
    assert low.dtype == exact.dtype == torch.float64 and low.shape == exact.shape
    difference = float((low - exact).abs().max())
    assert 0.0 < difference < 0.5, difference
    with pytest.raises(ValueError, match="precision must be one of"):
        Predictor(module, precision="16-mixed")
