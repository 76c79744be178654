"""The counterfactual evaluation on a synthetic counterfactual root built from the bundled highD
sample: F/ a copy, brake/ the copy with one ego braking after frame t, nothing else changed."""

import gzip
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
import torch

from epn_lightning.counterfactual_eval import counterfactual_manifest, evaluate_counterfactual
from epn_lightning.data.counterfactual import MANIFEST_COLUMNS, read_manifest
from epn_lightning.data.datamodule import HighDDataModule, bundled_root
from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.pairing import CounterfactualMismatchError
from epn_lightning.data.relations import FOLLOWER, RELATION_NAMES
from epn_lightning.errors import format_error
from epn_lightning.models import TrajectoryModule
from epn_lightning.plans import BRAKE_DECEL_MPS2, braking_distance
from epn_lightning.report.counterfactual import PAIR_COLUMNS
from epn_lightning.report.figures import SHIFT_SIZE_PX
from tests.run_helpers import FAST, png_size, read_csv, read_metrics, run_train
from tests.test_checkpoint_settings import write_checkpoint
from tests.test_cli_errors import assert_refused, run_script

LIMIT = 1500
"""data.limit_samples, as FAST's: the evaluated test split is the same subset in every test here."""
FRAME_RATE = 25.0
"""highD's raw frame rate (the sample's recordingMeta)."""


def factual_datamodule(root: Path, cache: Path) -> HighDDataModule:
    module = HighDDataModule(root=str(root), cache_dir=str(cache), limit_samples=LIMIT)
    module.setup("test")
    return module


def pick_scene(module: HighDDataModule) -> tuple[str, int, int]:
    """(recording, frame, ego_id) of the test split's scene with the most samples among those
    whose follower is less than 1 m beside a moving ego (so Newell's rule, gated at 1.5 m, makes
    it follow)."""
    count: dict[tuple[str, int, int], int] = {}
    candidates = set()
    for batch in module.test_dataloader():
        offset = (batch.ego_hist[:, -1, 0] - batch.hist[:, -1, 0]).abs()  # (B,)
        good = (batch.relation == FOLLOWER) & (offset < 1.0) & (batch.ego_speed > 15.0)  # (B,)
        for i in range(batch.batch_size):
            key = (module.recording_names[int(batch.recording[i])], int(batch.frame[i]), int(batch.ego_id[i]))
            count[key] = count.get(key, 0) + 1
            if good[i]:
                candidates.add(key)
    assert candidates, "no follower in the sample's test split"
    return max(sorted(candidates), key=lambda key: count[key])


def braked_tracks(tracks: pd.DataFrame, meta: pd.DataFrame, frame: int, ego: int) -> pd.Series:
    """The ego's new image x after `frame`: braking at BRAKE_DECEL_MPS2 from its speed at t to a
    standstill, along its direction of travel (drivingDirection 1 moves towards smaller x)."""
    rows = tracks[(tracks["id"] == ego) & (tracks["frame"] > frame)]
    at_t = tracks[(tracks["id"] == ego) & (tracks["frame"] == frame)].iloc[0]
    direction = int(meta.loc[meta["id"] == ego, "drivingDirection"].iloc[0])
    sign = -1.0 if direction == 1 else 1.0
    speed = torch.tensor([abs(float(at_t["xVelocity"]))], dtype=torch.float64)
    distance = braking_distance(speed, len(rows), FRAME_RATE, BRAKE_DECEL_MPS2)[0].numpy()  # (n,)
    return pd.Series(float(at_t["x"]) + sign * distance, index=rows["frame"].to_numpy())


def write_braked_world(source: Path, target: Path, frame: int, ego: int) -> pd.Series:
    """target = a copy of source with the ego's x after `frame` replaced (every other byte of
    the tracks file kept); returns the new x by frame."""
    shutil.copytree(source, target)
    tracks = pd.read_csv(source / "01_tracks.csv.gz")
    meta = pd.read_csv(source / "01_tracksMeta.csv")
    new_x = braked_tracks(tracks, meta, frame, ego)
    lines = gzip.decompress((source / "01_tracks.csv.gz").read_bytes()).decode().splitlines()
    header = lines[0].split(",")
    col_frame, col_id, col_x = header.index("frame"), header.index("id"), header.index("x")
    for n, line in enumerate(lines[1:], start=1):
        fields = line.split(",")
        if int(fields[col_id]) == ego and int(fields[col_frame]) > frame:
            fields[col_x] = f"{new_x[int(fields[col_frame])]:.6f}"
            lines[n] = ",".join(fields)
    (target / "01_tracks.csv.gz").write_bytes(gzip.compress(("\n".join(lines) + "\n").encode(), 1))
    return new_x


def write_manifest(root: Path, rows: list[dict]) -> None:
    pd.DataFrame(rows, columns=list(MANIFEST_COLUMNS)).to_csv(root / "manifest.csv", index=False)


class Root:
    """The synthetic root and what the tests compute by hand from it."""

    def __init__(self, path: Path, scene: tuple[str, int, int], new_x: pd.Series, cache: Path) -> None:
        self.path, self.scene, self.new_x, self.cache = path, scene, new_x, cache


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory, shared_cache_dir: Path) -> Root:
    path = tmp_path_factory.mktemp("cf") / "root"
    factual = path / "F"
    factual.mkdir(parents=True)
    for file in bundled_root("highd").glob("01_*"):
        shutil.copy(file, factual / file.name)
    scene = pick_scene(factual_datamodule(factual, shared_cache_dir))
    recording, frame, ego = scene
    new_x = write_braked_world(factual, path / "brake", frame, ego)
    row = dict(scene=0, intervention="brake", recording=recording.split("_")[0], frame=frame, ego_id=ego)
    write_manifest(path, [{**row, "accel_mps2": -BRAKE_DECEL_MPS2, "lane_offset": 0}])
    return Root(path, scene, new_x, shared_cache_dir)


def scene_pairs(module: HighDDataModule, scene: tuple[str, int, int]) -> tuple[int, int]:
    """(samples, followers) of the scene in the evaluated test split, counted from its batches."""
    samples = followers = 0
    for batch in module.test_dataloader():
        names = [module.recording_names[int(r)] for r in batch.recording]
        hit = (
            torch.tensor([n == scene[0] for n in names])
            & (batch.frame == scene[1])
            & (batch.ego_id == scene[2])
        )
        samples += int(hit.sum())
        followers += int((hit & (batch.relation == FOLLOWER)).sum())
    return samples, followers


def run(root: Root, variant: str) -> dict:
    module = factual_datamodule(root.path, root.cache)
    return evaluate_counterfactual(TrajectoryModule(variant), module, read_manifest(root.path)).block


@pytest.mark.parametrize("variant", ["constant_velocity", "epn_no_plan"])
def test_nobody_else_moved_and_a_model_without_the_plan_predicts_no_shift(root: Root, variant: str) -> None:
    block = run(root, variant)
    brake = block["interventions"]["brake"]
    samples, followers = scene_pairs(factual_datamodule(root.path, root.cache), root.scene)
    assert samples > 1 and followers == 1
    assert (brake["scenes"], brake["samples"], brake["unpaired"]) == (1, samples, 0)
    assert sum(g["samples"] for g in brake["by_relation"].values()) == samples
    assert brake["by_relation"]["follower"]["samples"] == followers
    for group in [brake, *(g for g in brake["by_relation"].values() if g["samples"])]:
        # the same target futures in both worlds, the same prediction (z drawn alike for EPN)
        assert group["true_shift_m"] == 0.0 and group["no_reaction_rmse_m"] == 0.0
        assert group["pred_shift_m"] == 0.0 and group["shift_rmse_m"] == 0.0
        assert group["rmse_counterfactual"] == group["rmse_factual"]
        assert group["rmse_factual"]["5s"] > 0.0
    assert "lateral_true_shift_m" not in brake
    empty = [g for g in brake["by_relation"].values() if not g["samples"]]
    assert all(g["pred_shift_m"] is None and g["rmse_factual"]["5s"] is None for g in empty)


def test_newell_follower_moves_back_by_the_braked_ego_motion(root: Root) -> None:
    """Newell's follower repeats the ego's motion 1 s later: its 5 s position moves by the change
    of the ego's position at 4 s, here computed from the raw tracks; every other target stays."""
    model = TrajectoryModule("newell_following")
    block = evaluate_counterfactual(
        model, factual_datamodule(root.path, root.cache), read_manifest(root.path)
    ).block
    _, frame, ego = root.scene
    tracks = pd.read_csv(root.path / "F" / "01_tracks.csv.gz")
    direction = (
        pd.read_csv(root.path / "F" / "01_tracksMeta.csv").set_index("id").loc[ego, "drivingDirection"]
    )
    later = frame + round((5.0 - model.hparams.net["newell_delay_s"]) * FRAME_RATE)
    recorded = float(tracks[(tracks["id"] == ego) & (tracks["frame"] == later)]["x"].iloc[0])
    expected = (root.new_x[later] - recorded) * (-1.0 if direction == 1 else 1.0)
    assert expected < -5.0  # braking at 3 m/s² from over 15 m/s leaves the ego metres behind
    brake = block["interventions"]["brake"]
    follower = brake["by_relation"]["follower"]
    assert follower["pred_shift_m"] == pytest.approx(expected, abs=1e-3)
    assert follower["shift_rmse_m"] == pytest.approx(abs(expected), abs=1e-3)
    assert follower["true_shift_m"] == 0.0 and follower["no_reaction_rmse_m"] == 0.0
    assert brake["pred_shift_m"] == pytest.approx(expected / brake["samples"], abs=1e-3)
    for name in RELATION_NAMES[1:]:
        group = brake["by_relation"][name]
        assert group["samples"] == 0 or group["pred_shift_m"] == 0.0
    # the follower's prediction moved, its truth did not: a worse RMSE in the braked world
    assert follower["rmse_counterfactual"]["5s"] > follower["rmse_factual"]["5s"]


def test_a_world_whose_history_differs_is_refused_naming_the_scene(root: Root, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    bad.mkdir()
    shutil.copytree(root.path / "F", bad / "F")
    recording, frame, ego = root.scene
    assert len(write_braked_world(bad / "F", bad / "brake", frame - 50, ego)) > 50  # changed before t
    shutil.copy(root.path / "manifest.csv", bad / "manifest.csv")
    module = factual_datamodule(bad, root.cache)
    with pytest.raises(CounterfactualMismatchError) as raised:
        evaluate_counterfactual(TrajectoryModule("constant_velocity"), module, read_manifest(bad))
    message = str(raised.value)
    assert message.startswith(f"{bad / 'brake'}: expected the same rows as F/")
    assert f"scene 0 (recording {recording}, frame {frame}, ego {ego}), target " in message
    assert "the ego's positions" in message and "the target's positions" not in message


def bad_manifests(root: Root, tmp_path: Path) -> dict[str, tuple[Path, tuple[str, ...]]]:
    """name -> (root, parts of the one error line)."""
    table = pd.read_csv(root.path / "manifest.csv", dtype={"recording": str})
    cases: dict[str, tuple[Path, tuple[str, ...]]] = {}
    for name, change, parts in (
        ("no_column", lambda t: t.drop(columns="ego_id"), ("manifest.csv", "no column ego_id")),
        (
            "unknown",
            lambda t: t.assign(intervention="swerve"),
            ("manifest.csv, line 2, column intervention", "'swerve'"),
        ),
        (
            "no_world",
            lambda t: pd.concat([t, t.assign(intervention="left", lane_offset=1)]),
            ("manifest.csv", "a world directory left/ beside it"),
        ),
    ):
        bad = tmp_path / name
        (bad / "F").mkdir(parents=True)
        (bad / "brake").mkdir()
        for file in (root.path / "F").iterdir():
            (bad / "F" / file.name).symlink_to(file)
        change(table).to_csv(bad / "manifest.csv", index=False)
        cases[name] = (bad, parts)
    return cases


@pytest.mark.parametrize("name", ["unknown", "no_world"])
def test_a_bad_manifest_is_one_error_line_of_epn_eval(root: Root, tmp_path: Path, name: str) -> None:
    checkpoint = write_checkpoint(TrajectoryModule("constant_velocity"), tmp_path / "cv.ckpt")
    bad, parts = bad_manifests(root, tmp_path)[name]
    result = run_script(
        "epn-eval",
        f"ckpt_path={checkpoint}",
        f"paths.cache_dir={root.cache}",
        f"data.root={bad}",
        f"hydra.run.dir={tmp_path / 'run'}",
    )
    assert_refused(result, "epn-eval", str(bad / "manifest.csv"), *parts)


def test_a_manifest_without_a_column_is_refused_as_epn_eval_prints_it(root: Root, tmp_path: Path) -> None:
    """The same path as above (a DataFormatError from counterfactual_manifest), without a process."""
    bad, parts = bad_manifests(root, tmp_path)["no_column"]
    with pytest.raises(DataFormatError) as raised:
        counterfactual_manifest(HighDDataModule(root=str(bad), cache_dir=str(root.cache)))
    text = format_error("epn-eval", raised.value)
    assert text.startswith("epn-eval: error: ") and "\n" not in text
    assert all(part in text for part in parts), text


def test_epn_train_newell_following_writes_the_counterfactual_block(root: Root, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    run_train(run_dir, root.cache, *FAST, "logger=csv", "model=newell_following", f"data.root={root.path}")
    block = read_metrics(run_dir)["counterfactual"]
    assert set(block) == {"protocol", "root", "horizon", "interventions"}
    assert (block["protocol"], block["horizon"], block["root"]) == ("unimodal", "5s", str(root.path))
    brake = block["interventions"]["brake"]
    group_keys = {
        "samples",
        "true_shift_m",
        "pred_shift_m",
        "shift_rmse_m",
        "no_reaction_rmse_m",
        "shift_ratio",
        "shift_ratio_ci95",
        "rmse_counterfactual",
        "rmse_factual",
    }
    assert set(brake) == group_keys | {"scenes", "unpaired", "by_relation"}
    # the fixture's truth does not move (the follower is far behind): no ratio and no interval
    assert all(
        g["shift_ratio"] is None and g["shift_ratio_ci95"] is None for g in brake["by_relation"].values()
    )
    assert set(brake["by_relation"]) == set(RELATION_NAMES)
    assert all(set(g) == group_keys for g in brake["by_relation"].values())
    assert brake["by_relation"]["follower"]["pred_shift_m"] < -5.0
    assert list(brake["rmse_factual"]) == ["1s", "2s", "3s", "4s", "5s"]
    header, rows = read_csv(run_dir / "counterfactual.csv")
    assert header[:3] == ["intervention", "relation", "samples"]
    assert [(r["intervention"], r["relation"]) for r in rows] == [("brake", "all")] + [
        ("brake", name) for name in RELATION_NAMES
    ]
    assert float(rows[1]["pred_shift_m"]) == pytest.approx(brake["by_relation"]["follower"]["pred_shift_m"])
    assert [rows[1][k] for k in ("shift_ratio", "shift_ratio_ci95_low", "shift_ratio_ci95_high")] == [
        "",
        "",
        "",
    ]
    markdown = (run_dir / "counterfactual.md").read_text()
    assert f"{brake['by_relation']['follower']['pred_shift_m']:.2f}" in markdown
    assert png_size(run_dir / "counterfactual_shift.png") == SHIFT_SIZE_PX
    assert json.loads((run_dir / "metrics.json").read_text())["samples"] > 0
    pairs = pd.read_csv(run_dir / "counterfactual_pairs.csv")  # one row per pair, the block's values
    assert tuple(pairs.columns) == PAIR_COLUMNS and {"scene", "target_id", "pred_shift_m"} <= set(
        PAIR_COLUMNS
    )
    assert len(pairs) == brake["samples"] and not pairs.duplicated(["scene", "target_id"]).any()
    assert set(pairs["scene"]) <= set(read_manifest(root.path).scenes("brake")["scene"])
    for name, group in pairs.groupby("relation"):
        values = brake["by_relation"][name]
        assert len(group) == values["samples"]
        assert group["true_shift_m"].mean() == pytest.approx(values["true_shift_m"], abs=1e-3)
        assert group["pred_shift_m"].mean() == pytest.approx(values["pred_shift_m"], abs=1e-3)
