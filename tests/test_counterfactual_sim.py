"""Counterfactual scenes from SUMO (sim/counterfactual.py): the layout of scenes in a recording,
the bundled sample's paired worlds, and a regeneration through the CLI."""

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from epn_lightning.data.counterfactual import FACTUAL_WORLD, read_manifest
from epn_lightning.data.datamodule import bundled_root
from epn_lightning.data.highd import read_highd
from epn_lightning.sim import simulate as sim
from epn_lightning.sim.counterfactual import (
    INTERVENTION_SETTINGS,
    PARTNER_GAP_M,
    Scene,
    SceneLayout,
    TraciRun,
    UnreadableWorldError,
    branch_run,
    check_readable,
    close_partner,
    main_run,
    prepare_setup,
    replay_noise,
    road_of,
    scene_futures,
    scene_rows,
)

BUNDLED = bundled_root("highd-counterfactual")


def test_scene_layout_puts_t_on_the_sample_grid_and_scenes_apart() -> None:
    layout = SceneLayout.of(0.04)  # highD, 25 Hz: 5 raw frames per 5 Hz sample
    assert layout.history_steps == 105 and layout.future_steps == 135
    assert layout.stride >= layout.history_steps + layout.future_steps + 20  # 0.8 s gap
    for scene in range(4):
        assert layout.frame(scene) % 5 == 0  # the readers keep frames with frame % 5 == 0
        first = layout.t_step(scene) - layout.history_steps + 1
        assert first == scene * layout.stride
    assert SceneLayout.of(0.1).frame(3) % 2 == 0  # NGSIM, 10 Hz


def test_scene_rows_take_history_from_before_and_future_from_after_t() -> None:
    layout = SceneLayout.of(0.1)  # history 42 steps, future 54
    times = np.round(np.arange(95.0, 106.0, 0.1), 2)
    rows = pd.DataFrame({"sid": ["a"] * len(times) + ["b"] * len(times), "time": np.tile(times, 2)})
    scene = Scene(100.0, Path("s.xml"), "b", "main", ("b", "a"), 1, 1)
    before = scene_rows(rows, scene, 2, layout, after=False)
    after = scene_rows(rows, scene, 2, layout, after=True)
    assert set(before["vid"]) == {3001, 3002} and dict(zip(before["sid"], before["vid"], strict=True)) == {
        "b": 3001,
        "a": 3002,
    }
    assert before["time"].max() == 100.0 and before["time"].min() == pytest.approx(100.0 - 4.1)
    assert after["time"].min() == pytest.approx(100.1) and after["time"].max() == pytest.approx(105.4)
    assert before["step"].max() == layout.t_step(2) and after["step"].min() == layout.t_step(2) + 1


def test_a_scene_whose_lane_change_was_not_carried_out_keeps_its_factual_future() -> None:
    """An aborted lane change can jump sideways in one step; the world then holds the factual
    future for that scene, and its own run for the scenes the manifest names."""
    first = Scene(10.0, Path("a.xml"), "e1", "main", ("e1",), 1, 0)
    second = Scene(16.0, Path("b.xml"), "e2", "main", ("e2",), 1, 0)
    runs = {
        world: {time: pd.DataFrame({"run": [f"{world}@{time:g}"]}) for time in (10.0, 16.0)}
        for world in (FACTUAL_WORLD, "left")
    }
    carried = {FACTUAL_WORLD: {"10.0:e1": True, "16.0:e2": True}, "left": {"10.0:e1": True, "16.0:e2": False}}
    chosen = scene_futures(runs, carried, "left", [first, second])
    assert [frame["run"].item() for frame in chosen] == ["left@10", "F@16"]
    factual = scene_futures(runs, carried, FACTUAL_WORLD, [first, second])
    assert [frame["run"].item() for frame in factual] == ["F@10", "F@16"]


def test_a_world_the_reader_refuses_is_one_error_naming_world_file_and_line(tmp_path: Path) -> None:
    world = tmp_path / "left"
    world.mkdir()
    for path in (BUNDLED / "left").iterdir():
        (world / path.name).write_bytes(path.read_bytes())
    tracks = pd.read_csv(world / "01_tracks.csv.gz")
    tracks.loc[7, "yAcceleration"] = -38.65
    tracks.to_csv(world / "01_tracks.csv.gz", index=False)
    check_readable(BUNDLED, sim.PRESETS["highd-interaction"], [FACTUAL_WORLD, "left"])
    with pytest.raises(UnreadableWorldError) as error:
        check_readable(tmp_path, sim.PRESETS["highd-interaction"], ["left"])
    message = str(error.value)
    assert message.startswith("world left does not read back: ") and "01_tracks.csv.gz, line 9" in message
    assert "column yAcceleration" in message and "-38.65" in message


def test_a_partner_must_exist_and_be_close() -> None:
    """TraCI's getFollower may name a vehicle beyond the distance asked for: its gap decides."""
    assert close_partner(("v", 12.0)) and close_partner(("v", PARTNER_GAP_M))
    assert not close_partner(("v", PARTNER_GAP_M + 0.1)) and not close_partner(("", -1.0))
    assert not close_partner(None) and not close_partner(("v", -1.0))


def test_replay_noise_is_the_distance_of_the_same_vehicle_at_the_same_time() -> None:
    a = pd.DataFrame({"sid": ["v", "v", "w"], "time": [1.0, 2.0, 1.0], "x": [0.0, 1.0, 5.0], "y": 0.0})
    b = pd.DataFrame({"sid": ["v", "v", "w"], "time": [1.0, 2.0, 1.0], "x": [0.0, 1.3, 5.0], "y": 0.4})
    noise = replay_noise(a, b, horizon_s=5.0)
    assert noise["rows"] == 3 and noise["max_m"] == pytest.approx(0.5)


def _tracks(world: str) -> pd.DataFrame:
    return pd.read_csv(BUNDLED / world / "01_tracks.csv.gz")


def test_bundled_worlds_share_every_history_and_differ_after_t() -> None:
    manifest = read_manifest(BUNDLED)
    assert set(manifest.interventions) == set(INTERVENTION_SETTINGS)
    factual = _tracks(FACTUAL_WORLD).set_index(["id", "frame"]).sort_index()
    shortfall: dict[str, list[float]] = {}
    for kind in manifest.interventions:
        world = _tracks(kind).set_index(["id", "frame"]).sort_index()
        for row in manifest.scenes(kind).itertuples():
            scene_ids = factual.index.get_level_values("id")
            in_scene = (scene_ids // 1000 == row.scene + 1) & (
                factual.index.get_level_values("frame") <= row.frame
            )
            past = factual[in_scene]
            pd.testing.assert_frame_equal(
                past[["x", "y", "laneId"]], world.loc[past.index, ["x", "y", "laneId"]]
            )
            ego_f, ego_w = factual.loc[row.ego_id], world.loc[row.ego_id]
            sign = 1.0 if ego_f["xVelocity"].iloc[0] > 0 else -1.0  # drivingDirection 2 moves to +x
            last = min(ego_f.index.max(), ego_w.index.max())
            travelled_f = sign * (ego_f.loc[last, "x"] - ego_f.loc[row.frame, "x"])
            travelled_w = sign * (ego_w.loc[last, "x"] - ego_w.loc[row.frame, "x"])
            if kind in ("brake", "hard_brake"):  # never further; an ego braking anyway stays close
                assert travelled_w <= travelled_f + 0.5, (kind, row.scene)
                shortfall.setdefault(kind, []).append(travelled_f - travelled_w)
            elif kind == "accelerate":  # further, unless held back (it may not change lanes to pass)
                shortfall.setdefault(kind, []).append(travelled_f - travelled_w)
            else:  # the commanded lane change happened: the ego's laneId moved
                assert ego_w.loc[last, "laneId"] != ego_f.loc[row.frame, "laneId"], (kind, row.scene)
    assert np.median(shortfall["brake"]) > 5.0 and np.median(shortfall["hard_brake"]) > np.median(
        shortfall["brake"]
    )
    assert np.median(shortfall["accelerate"]) < 0.0


def test_bundled_worlds_read_as_highd_with_a_sample_at_each_scene() -> None:
    recordings = {r.name: r for r in read_highd(BUNDLED / "brake", sample_rate_hz=5.0)}
    manifest = read_manifest(BUNDLED).scenes("brake")
    for row in manifest.itertuples():
        assert any(row.recording in name for name in recordings), (row.recording, list(recordings))
    tracks = pd.concat([r.tracks for r in recordings.values()])
    at_t = tracks.merge(manifest, left_on=["vehicle_id", "frame"], right_on=["ego_id", "frame"])
    assert len(at_t) == len(manifest)  # every ego is in view at its scene's t


@pytest.mark.slow
def test_regeneration_through_the_cli_repeats_within_the_replay_noise(tmp_path: Path) -> None:
    """Two short runs of the CLI with the same seed choose the same scenes and egos and write
    the same histories; after t the worlds agree to within the replay noise floor (a state
    reloaded by SUMO does not replay bit for bit; replay.json measures by how much)."""
    outs = [tmp_path / "a", tmp_path / "b"]
    for out in outs:
        command = [
            sys.executable, "-m", "epn_lightning.sim.counterfactual", "--preset", "highd-interaction",
            "--duration", "30", "--every", "6", "--interventions", "brake,left", "--replays", "1",
            "--quiet", "--out", str(out),
        ]  # fmt: skip
        result = subprocess.run(command, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stderr[-3000:]
        assert "Retrying" not in result.stdout
    manifests = [read_manifest(out).table for out in outs]
    pd.testing.assert_frame_equal(manifests[0], manifests[1])
    assert set(manifests[0]["intervention"]) <= {"brake", "left"} and len(manifests[0]) >= 2
    t_frame = dict(zip(manifests[0]["scene"], manifests[0]["frame"], strict=False))
    noise = json.loads((outs[0] / "replay.json").read_text())["replay_noise_5s"]
    assert len(noise) == 1 and noise[0]["max_m"] < 1.0

    for world in (FACTUAL_WORLD, "brake", "left"):
        a, b = (pd.read_csv(out / world / "01_tracks.csv.gz").set_index(["id", "frame"]) for out in outs)
        common = a.index.intersection(b.index)
        assert len(common) >= 0.95 * max(len(a), len(b)), world
        frame_t = np.array([t_frame[i // 1000 - 1] for i in common.get_level_values("id")])
        past = common[common.get_level_values("frame") <= frame_t]
        pd.testing.assert_frame_equal(a.loc[past, ["x", "y", "laneId"]], b.loc[past, ["x", "y", "laneId"]])
        gap = np.hypot(a.loc[common, "x"] - b.loc[common, "x"], a.loc[common, "y"] - b.loc[common, "y"])
        assert float(gap.max()) < 2.0, world
    assert not (tmp_path / "a.partial").exists()


def test_no_scene_is_one_error_line_and_writes_nothing(tmp_path: Path) -> None:
    """A recording shorter than history + future has no saved time, so no ego: one line, exit 2."""
    out = tmp_path / "none"
    command = [
        sys.executable, "-m", "epn_lightning.sim.counterfactual", "--preset", "highd-interaction",
        "--duration", "5", "--every", "6", "--quiet", "--out", str(out),
    ]  # fmt: skip
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert "error: no ego at the 0 saved times" in result.stderr and not out.exists()


def test_runs_started_side_by_side_each_reach_their_own_simulation(tmp_path: Path) -> None:
    """Six SUMO runs started at once from six threads, each beginning at its own time: every
    TraCI connection reports its own run's time and net file (no two share a port)."""
    setup = prepare_setup(sim.PRESETS["highd-interaction"], 1, tmp_path)
    begins = [float(b) for b in range(0, 60, 10)]
    reached: dict[float, tuple[float, str]] = {}

    def start(begin: float) -> None:
        run = TraciRun(setup.command(begin, begin + 5.0, tmp_path / f"fcd_{begin:.0f}.csv", []))
        try:
            reached[begin] = (run.traci.simulation.getTime(), run.traci.simulation.getOption("net-file"))
        finally:
            run.close()

    with ThreadPoolExecutor(max_workers=len(begins)) as pool:
        list(pool.map(start, begins))
    assert {begin: time for begin, (time, _) in reached.items()} == {begin: begin for begin in begins}
    assert {Path(net).resolve() for _, net in reached.values()} == {setup.net.resolve()}


@pytest.mark.slow
def test_a_braked_ego_asks_no_neighbour_to_make_room(tmp_path: Path) -> None:
    """SUMO 1.28, seed 10 of highd-interaction, t = 232.2 s: the westbound ego wants to change
    into the next lane, whose car close behind it (west.1.105) is already slowing to let it in.
    Braked in its lane with its wishes left, the ego still asks that car to yield, and it stops
    behind an ego that stays a lane away; with the wishes off (the generator's default) it drives
    on past it."""
    preset = replace(sim.PRESETS["highd-interaction"], duration_s=420.0)
    road = road_of(preset)
    setup = prepare_setup(preset, 10, tmp_path)
    scenes = main_run(setup, road, [232.2], tmp_path, tmp_path / "main.csv")
    (scene,) = [s for s in scenes if s.ego == "west.1.97"]
    target = "west.1.105"
    assert target in scene.kept
    speed_at_5s = {}
    for keep in (True, False):
        fcd = tmp_path / f"brake_{keep}.csv"
        brake = INTERVENTION_SETTINGS["brake"]
        done = branch_run(setup, road, scene.time, scene.state, [scene], brake, fcd, keep)
        assert done == {scene.ego: True}
        rows = sim.read_fcd_rows(fcd, setup.types)
        own = rows[rows["sid"] == target].sort_values("time")
        speed_at_5s[keep] = float(own["speed"].iloc[-1])
        ego_lateral = rows.loc[rows["sid"] == scene.ego, "y"]
        assert float(ego_lateral.max() - ego_lateral.min()) < 0.2  # the ego keeps its lane either way
    assert speed_at_5s[True] < 0.5  # yields to a lane change that never comes
    assert speed_at_5s[False] > 10.0
