"""Tests of the SUMO-based simulator and of the bundled simulated sample data."""

from __future__ import annotations

import gzip
import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from epn_lightning.atomic import atomic_write_bytes
from epn_lightning.data.maneuvers import longitudinal_labels
from epn_lightning.sim import writers as sw
from epn_lightning.units import FT_TO_M

SAMPLE = Path(__file__).resolve().parents[1] / "src" / "epn_lightning" / "sample_data"
HIGHD_TRACK_COLUMNS = (
    "frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,"
    "backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,"
    "leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId"
).split(",")
HIGHD_META_COLUMNS = (
    "id,width,height,initialFrame,finalFrame,numFrames,class,drivingDirection,traveledDistance,"
    "minXVelocity,maxXVelocity,meanXVelocity,minDHW,minTHW,minTTC,numLaneChanges"
).split(",")
HIGHD_RECORDING_COLUMNS = (
    "id,frameRate,locationId,speedLimit,month,weekDay,startTime,duration,totalDrivenDistance,"
    "totalDrivenTime,numVehicles,numCars,numTrucks,upperLaneMarkings,lowerLaneMarkings"
).split(",")
NGSIM_NAMES = (
    "Vehicle_ID Frame_ID Total_Frames Global_Time Local_X Local_Y Global_X Global_Y v_Length v_Width "
    "v_Class v_Vel v_Acc Lane_ID Preceding Following Space_Headway Time_Headway"
).split()


# --------------------------------------------------------------------------- helpers, by hand


def test_per_vehicle_gradient_central_inside_one_sided_at_ends() -> None:
    values = np.array([0.0, 1.0, 4.0, 10.0, 10.0, 7.0])
    vid = np.array([1, 1, 1, 2, 2, 3])
    got = sw.per_vehicle_gradient(values, vid, dt=0.5)
    # vehicle 1: (1-0)/0.5, (4-0)/1.0, (4-1)/0.5; vehicle 2: constant; vehicle 3: one row
    np.testing.assert_allclose(got, [2.0, 4.0, 6.0, 0.0, 0.0, 0.0])
    backward = sw.per_vehicle_gradient(values, vid, dt=0.5, backward=True)
    # vehicle 1: first row 0, then (1-0)/0.5, (4-1)/0.5; vehicle 2: 0, 0; vehicle 3: one row
    np.testing.assert_allclose(backward, [0.0, 2.0, 6.0, 0.0, 0.0, 0.0])


def test_lane_changes_counts_only_within_a_vehicle() -> None:
    lane = np.array([2, 2, 3, 3, 6, 7, 7])
    vid = np.array([1, 1, 1, 1, 2, 2, 2])
    assert sw.lane_changes(lane, vid).tolist() == [0, 0, 1, 0, 0, 1, 0]


def test_find_neighbours_same_lane_and_sides() -> None:
    frame = np.array([1, 1, 1, 1, 2])
    lane = np.array([1, 1, 2, 2, 1])
    s = np.array([0.0, 10.0, 3.0, 30.0, 10.0])
    length = np.full(5, 4.0)
    nb = sw.find_neighbours(frame, lane, s, length, lane - 1, lane + 1)
    assert nb.preceding.tolist() == [1, -1, 3, -1, -1]
    assert nb.following.tolist() == [-1, 0, -1, 2, -1]
    # row 0 (s=0): row 2 (s=3) overlaps, |3-0| < 4 -> alongside; row 3 ahead -> right preceding
    assert nb.right_alongside.tolist() == [2, -1, -1, -1, -1]
    assert nb.right_preceding.tolist() == [3, 3, -1, -1, -1]
    # row 1 (s=10): row 2 is 7 m behind (no overlap) -> right following
    assert nb.right_following.tolist() == [-1, 2, -1, -1, -1]
    # rows 2 and 3 (lane 2): lane 1 is their left lane; row 2 (s=3) has row 0 alongside
    assert nb.left_alongside.tolist() == [-1, -1, 0, -1, -1]
    assert nb.left_preceding.tolist() == [-1, -1, 1, -1, -1]
    assert nb.left_following.tolist() == [-1, -1, -1, 1, -1]
    assert sw.ids_of(nb.preceding, np.array([11, 12, 13, 14, 15])).tolist() == [12, 0, 14, 0, 0]


def test_gzip_deterministic_and_atomic_write(tmp_path: Path) -> None:
    data = b"1 2 3\n" * 100
    assert sw.gzip_deterministic(data) == sw.gzip_deterministic(data)
    out = atomic_write_bytes(tmp_path / "a" / "f.gz", sw.gzip_deterministic(data))
    assert gzip.decompress(out.read_bytes()) == data
    assert [p.name for p in out.parent.iterdir()] == ["f.gz"]


def test_correlated_noise_std_and_lag_one_correlation() -> None:
    noise = sw.correlated_noise(200_000, np.random.default_rng(0), std=0.3, corr_steps=2.5)
    assert noise.std() == pytest.approx(0.3, rel=0.03)
    lag1 = np.corrcoef(noise[1:], noise[:-1])[0, 1]
    assert lag1 == pytest.approx(np.exp(-1.0 / (4 * 2.5**2)), abs=0.01)  # Gaussian kernel: exp(-k²/4σ²)


def _fcd(rows: list[tuple]) -> pd.DataFrame:
    cols = ["vid", "step", "x", "y", "heading", "speed", "accel", "lane", "vclass", "length", "width"]
    return pd.DataFrame(rows, columns=cols)


def test_highd_tables_image_axes_top_left_box_and_lanes() -> None:
    geo = sw.HighDGeometry(490.0, 910.0, 20.0, (8.0, 11.75, 15.5, 19.25), (21.0, 24.75, 28.5, 32.25))
    fcd = _fcd(
        [
            (1, 0, 600.0, -2.875, 0.0, 30.0, 0.0, "east_2", 2, 4.0, 2.0),  # moving right, lower lanes
            (1, 1, 601.2, -2.875, 0.0, 30.0, 0.0, "east_2", 2, 4.0, 2.0),
            (2, 0, 700.0, 10.0, np.pi, 30.0, 0.0, "west_0", 3, 16.0, 2.5),  # moving left, upper lanes
            (3, 0, 100.0, 10.0, np.pi, 30.0, 0.0, "west_0", 2, 4.0, 2.0),  # outside the view
        ]
    )
    tracks, meta, rec = sw.highd_tables(fcd, geo, frame_rate=25.0)
    assert list(tracks.columns) == HIGHD_TRACK_COLUMNS
    assert list(meta.columns) == HIGHD_META_COLUMNS
    assert list(rec.columns) == HIGHD_RECORDING_COLUMNS
    east = tracks[tracks["id"] == 1].iloc[0]
    # centre (598, -2.875) -> image (108, 22.875); top-left = centre - (length, width) / 2
    assert (east["x"], east["y"], east["width"], east["height"]) == (106.0, 21.88, 4.0, 2.0)
    assert (east["xVelocity"], east["laneId"], east["frame"]) == (30.0, 6, 1)
    west = tracks[tracks["id"] == 2].iloc[0]
    # centre (708, 10) -> image (218, 10); box spans x 210..226
    assert (west["x"], west["y"], west["xVelocity"], west["laneId"]) == (210.0, 8.75, -30.0, 2)
    assert set(tracks["id"]) == {1, 2}
    assert meta.set_index("id")["drivingDirection"].to_dict() == {1: 2, 2: 1}
    assert meta.set_index("id")["class"].to_dict() == {1: "Car", 2: "Truck"}
    assert rec.loc[0, "upperLaneMarkings"] == "8.00;11.75;15.50;19.25"
    assert (rec.loc[0, "numCars"], rec.loc[0, "numTrucks"]) == (1, 1)


@pytest.mark.parametrize("backward", [False, True])
def test_a_heading_turned_within_one_frame_gives_an_acceleration_within_the_readers_bound(
    backward: bool,
) -> None:
    """A 10 m/s car whose heading SUMO turns between two 25 Hz frames: 10 sin(turn) m/s of
    lateral velocity over one frame (backward differences) or two (central). 0.1 rad gives
    25.0 or 12.5 m/s² (kept); 0.3 rad gives 73.9 or 36.9 m/s², written as the bound, 30."""
    import math

    from epn_lightning.data.plausibility import MAX_ACCEL_M_S2

    geo = sw.HighDGeometry(490.0, 910.0, 20.0, (8.0, 11.75, 15.5, 19.25), (21.0, 24.75, 28.5, 32.25))
    frames = 1 if backward else 2
    for turn in (0.1, 0.3):
        rows = [
            (1, k, 600.0 + 0.4 * k, -2.875, -turn if k >= 2 else 0.0, 10.0, 0.0, "east_2", 2, 4.0, 2.0)
            for k in range(4)
        ]
        tracks, _, _ = sw.highd_tables(_fcd(rows), geo, frame_rate=25.0, backward=backward)
        difference = 10.0 * math.sin(turn) / (frames * 0.04)
        expected = min(difference, MAX_ACCEL_M_S2)
        assert tracks["yAcceleration"].abs().max() == pytest.approx(expected, abs=0.006), (turn, backward)
        assert (difference > MAX_ACCEL_M_S2) == (turn == 0.3)


def test_ngsim_table_feet_front_bumper_and_lane(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sw, "NGSIM_POSITION_NOISE_FT", 0.0)
    w = 12 * FT_TO_M
    geo = sw.NgsimGeometry(-60.0, 580.0, 0.0, 12.0, 6, {"ramp_in_0": 7})
    y_lane3 = -2.5 * w  # centre of lane 3 (from the left edge)
    fcd = _fcd(
        [(1, k, -60.0 + 1.0 * k, y_lane3, 0.0, 10.0, 0.0, "aux_3", 2, 4.5, 1.8) for k in range(4)]
        + [(2, 2, 0.0, -5.5 * w, 0.0, 10.0, 0.0, "ramp_in_0", 3, 12.0, 2.5)]
    )
    t = sw.ngsim_table(fcd, geo, step_length=0.1, rng=np.random.default_rng(0))
    assert list(t.columns) == NGSIM_NAMES
    v1 = t[t["Vehicle_ID"] == 1]
    np.testing.assert_allclose(v1["Local_Y"], np.round(np.arange(4) / FT_TO_M, 2))
    np.testing.assert_allclose(v1["Local_X"], round(30.0, 2))
    np.testing.assert_allclose(v1["v_Vel"], round(10.0 / FT_TO_M, 2), atol=0.06)  # 1 m per 0.1 s
    assert v1["Lane_ID"].tolist() == [3, 3, 3, 3]
    assert v1["Total_Frames"].tolist() == [4] * 4
    assert (np.diff(v1["Global_Time"]) == 100).all()
    ramp = t[t["Vehicle_ID"] == 2].iloc[0]
    assert (ramp["Lane_ID"], ramp["v_Class"], ramp["v_Length"]) == (7, 3, round(12.0 / FT_TO_M, 2))
    # in frame 3 vehicle 2 (ramp, lane 7) is not in vehicle 1's lane: no preceding
    assert (v1["Preceding"] == 0).all() and (v1["Time_Headway"] == sw.NGSIM_NO_HEADWAY_S).all()
    # paired counterfactual worlds: kept ids, SUMO's own speed (10 m/s) and acceleration (0.5 m/s^2)
    fcd["accel"] = 0.5
    causal = sw.ngsim_table(
        fcd, geo, 0.1, np.random.default_rng(0), renumber=False, noise_ft=0.0, backward=True
    )
    c1 = causal[causal["Vehicle_ID"] == 1]
    np.testing.assert_allclose(c1["v_Vel"], round(10.0 / FT_TO_M, 2))
    np.testing.assert_allclose(c1["v_Acc"], round(0.5 / FT_TO_M, 3))
    assert set(causal["Vehicle_ID"]) == {1, 2}


# --------------------------------------------------------------------------- bundled files


HIGHD_FOLDERS = ("highd", "highd-interaction")
NGSIM_FILES = {  # file, at least this many vehicles
    "ngsim/trajectories-sim.txt.gz": 800,
    "ngsim-interaction/trajectories-ngsim-interaction.txt.gz": 400,
}


@pytest.fixture(scope="module", params=HIGHD_FOLDERS)
def highd(request: pytest.FixtureRequest) -> tuple[str, pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    d = SAMPLE / request.param
    return (
        request.param,
        pd.read_csv(d / "01_tracks.csv.gz"),
        pd.read_csv(d / "01_tracksMeta.csv"),
        pd.read_csv(d / "01_recordingMeta.csv"),
    )


@pytest.fixture(scope="module", params=sorted(NGSIM_FILES))
def ngsim(request: pytest.FixtureRequest) -> tuple[pd.DataFrame, int]:
    table = pd.read_csv(SAMPLE / request.param, sep=r"\s+", header=None)
    return table, NGSIM_FILES[request.param]


def test_bundled_highd_columns_and_metadata(highd) -> None:
    _, tracks, meta, rec = highd
    assert list(tracks.columns) == HIGHD_TRACK_COLUMNS
    assert list(meta.columns) == HIGHD_META_COLUMNS
    assert list(rec.columns) == HIGHD_RECORDING_COLUMNS
    assert rec.loc[0, "frameRate"] == 25
    upper = [float(v) for v in rec.loc[0, "upperLaneMarkings"].split(";")]
    lower = [float(v) for v in rec.loc[0, "lowerLaneMarkings"].split(";")]
    assert len(upper) == len(lower) == 4
    np.testing.assert_allclose(np.diff(upper), 3.75, atol=0.02)
    np.testing.assert_allclose(np.diff(lower), 3.75, atol=0.02)
    assert upper[-1] < lower[0]
    assert rec.loc[0, "numVehicles"] == len(meta) >= 300
    assert set(meta["class"]) == {"Car", "Truck"}
    assert 0.10 <= (meta["class"] == "Truck").mean() <= 0.25


def test_bundled_highd_directions_lanes_and_frames(highd) -> None:
    name, tracks, meta, _ = highd
    direction = tracks["id"].map(meta.set_index("id")["drivingDirection"])
    moving = tracks["xVelocity"] != 0  # a vehicle stopped in a queue has no sign
    assert moving.mean() > 0.99
    assert ((direction == 1) == (tracks["xVelocity"] < 0))[moving].all()
    assert set(tracks.loc[direction == 1, "laneId"]) == {2, 3, 4}
    assert set(tracks.loc[direction == 2, "laneId"]) == {6, 7, 8}
    assert tracks["frame"].min() == 1
    counts = tracks.groupby("id").size()
    m = meta.set_index("id")
    assert (m["numFrames"] == counts).all()
    assert (m["finalFrame"] - m["initialFrame"] + 1 == m["numFrames"]).all()
    centre = tracks["x"] + tracks["width"] / 2
    assert centre.between(0.0, 420.0).all()
    assert (meta["numLaneChanges"] > 0).mean() >= 0.10
    if name == "highd":  # free flow: trucks are slower (in the interaction queues everyone is)
        speeds = meta.groupby("class")["meanXVelocity"].mean()
        assert speeds["Truck"] < speeds["Car"]


def test_bundled_highd_preceding_is_ahead_in_the_same_lane(highd) -> None:
    _, tracks, meta, _ = highd
    t = tracks[["frame", "id", "x", "laneId", "precedingId", "followingId", "xVelocity"]]
    pairs = t[t["precedingId"] > 0].merge(
        t, left_on=["frame", "precedingId"], right_on=["frame", "id"], suffixes=("", "_p")
    )
    assert len(pairs) == (t["precedingId"] > 0).sum() > 0
    assert (pairs["laneId"] == pairs["laneId_p"]).all()
    travel = np.where(pairs["id"].map(meta.set_index("id")["drivingDirection"]) == 1, -1.0, 1.0)
    ahead = travel * (pairs["x_p"] - pairs["x"])
    assert (ahead > 0).mean() > 0.99  # top-left x; equal-length boxes are strictly ahead
    assert (pairs["followingId_p"] == pairs["id"]).all()


def test_bundled_ngsim_columns_lanes_and_units(ngsim) -> None:
    raw, min_vehicles = ngsim
    t = raw.set_axis(NGSIM_NAMES, axis=1)
    assert raw.shape[1] == 18
    assert t.notna().all().all()
    lanes = set(t["Lane_ID"])
    assert {1, 2, 3, 4, 5, 6, 7, 8} <= lanes
    assert t["Vehicle_ID"].nunique() >= min_vehicles
    assert set(t["v_Class"]) <= {1, 2, 3}
    assert 20.0 <= t["v_Vel"].median() <= 100.0  # ft/s, not m/s
    assert t["v_Length"].median() == pytest.approx(15.0, abs=3.0)  # cars ~ 4.6 m
    assert t["Local_Y"].between(-5.0, 2105.0).all()
    counts = t.groupby("Vehicle_ID").size()
    assert (t.groupby("Vehicle_ID")["Total_Frames"].first() == counts).all()
    span = t.groupby("Vehicle_ID")["Frame_ID"].agg(lambda f: f.max() - f.min() + 1)
    assert (span == counts).all()
    assert ((t["Global_Time"] - t["Global_Time"].min()) == (t["Frame_ID"] - t["Frame_ID"].min()) * 100).all()
    stopped_or_none = t["Time_Headway"] == 9999.99
    assert (stopped_or_none | (t["Preceding"] > 0)).all()
    # the on-ramp lane 7 feeds the auxiliary lane 6: ramp vehicles show both
    ramp_ids = set(t.loc[t["Lane_ID"] == 7, "Vehicle_ID"])
    assert len(ramp_ids & set(t.loc[t["Lane_ID"] == 6, "Vehicle_ID"])) >= 0.9 * len(ramp_ids)


@pytest.mark.parametrize(
    ("folder", "reader", "names"),
    [
        ("highd-interaction", "highd", ["01_upper", "01_lower"]),
        ("ngsim-interaction", "ngsim", ["trajectories-ngsim-interaction"]),
    ],
)
def test_bundled_interaction_recordings_parse_with_the_readers(
    folder: str, reader: str, names: list[str]
) -> None:
    from epn_lightning.data.highd import read_highd
    from epn_lightning.data.ngsim import read_ngsim

    recordings = (read_highd if reader == "highd" else read_ngsim)(SAMPLE / folder)
    assert [r.name for r in recordings] == names
    for r in recordings:
        assert r.frame_rate == (25.0 if reader == "highd" else 10.0)
        assert r.num_vehicles >= 150 and len(r.tracks) > 100_000 / len(names)


def _interaction_counts(module: type, folder: str, cache_dir: Path) -> dict[str, float]:
    """Samples, braking samples (lon_label brake) and follower samples (the ego directly ahead in
    the target's lane at t) whose ego brakes (the braking rule applied to the ego), preprocessed by
    the project's own datamodule with the default settings."""
    dm = module(root=str(SAMPLE / folder), cache_dir=str(cache_dir))
    dm.setup()
    a, pre = dm.arrays, dm.preprocess
    target, ego = a["smp_target"].astype(np.int64), a["smp_ego"].astype(np.int64)
    follower = (a["row_lane"][target] == a["row_lane"][ego]) & (
        a["row_pos"][ego, 1] > a["row_pos"][target, 1]
    )
    rate = pre.sample_rate_hz
    past, future = round(pre.brake_past_s * rate), round(pre.brake_future_s * rate)
    start, end = a["row_track_start"], a["row_track_end"]
    ego_brakes = longitudinal_labels(ego, a["row_speed"], start, end, past, future, pre.brake_ratio) == 1
    return {
        "samples": target.size,
        "brake": int((a["smp_lon"] == 1).sum()),
        "follower_share": float(follower.mean()),
        "follower_ego_brakes": int((follower & ego_brakes).sum()),
    }


def test_interaction_presets_have_followers_whose_ego_brakes(shared_cache_dir: Path) -> None:
    """The point of the interaction presets: braking is common and so are followers whose ego (whose
    plan) brakes; in the free-flow highD-format sample both are rare."""
    from epn_lightning.data.datamodule import HighDDataModule, NGSIMDataModule

    free = _interaction_counts(HighDDataModule, "highd", shared_cache_dir)
    highd = _interaction_counts(HighDDataModule, "highd-interaction", shared_cache_dir)
    ngsim = _interaction_counts(NGSIMDataModule, "ngsim-interaction", shared_cache_dir)
    assert free["brake"] < 0.01 * free["samples"] and free["follower_ego_brakes"] < 50
    assert highd["samples"] > 40_000 and highd["brake"] > 0.10 * highd["samples"]
    assert ngsim["samples"] > 200_000 and ngsim["brake"] > 0.10 * ngsim["samples"]
    assert highd["follower_ego_brakes"] >= 500 and ngsim["follower_ego_brakes"] >= 5_000
    assert highd["follower_share"] > 3 * free["follower_share"]


def test_brakers_are_waypoints_on_their_departure_lane_and_seeded() -> None:
    """A preset's brakers: Poisson departures in time order, each with one waypoint (a stop with a
    speed) in the view on the lane it departed in, drawn from the preset's ranges; same seed, same
    routes; a preset without brakers has none."""
    import xml.etree.ElementTree as ET

    from epn_lightning.sim import simulate as sim

    preset = sim.PRESETS["ngsim-interaction"]
    b = preset.brakers
    assert b is not None
    text = sim._routes_xml(sim.NGSIM_TYPES, sim.NGSIM_ROUTES, preset, seed=3)
    assert text == sim._routes_xml(sim.NGSIM_TYPES, sim.NGSIM_ROUTES, preset, seed=3)
    assert text != sim._routes_xml(sim.NGSIM_TYPES, sim.NGSIM_ROUTES, preset, seed=4)
    vehicles = ET.fromstring(text).findall("vehicle")
    expected = b.vph * (preset.warmup_s + preset.duration_s) / 3600.0
    assert abs(len(vehicles) - expected) < 4 * np.sqrt(expected)
    departs = [float(v.attrib["depart"]) for v in vehicles]
    assert departs == sorted(departs)
    for v in vehicles:
        (stop,) = v.findall("stop")
        assert v.attrib["route"] == "main_main"
        assert stop.attrib["lane"] == f"aux_{int(v.attrib['departLane']) + 1}"
        start, end, speed = (float(stop.attrib[k]) for k in ("startPos", "endPos", "speed"))
        assert b.start_m[0] <= start <= b.start_m[1] and b.zone_m[0] <= end - start <= b.zone_m[1]
        assert b.speed[0] <= speed <= b.speed[1]
    plain = sim._routes_xml(sim.NGSIM_TYPES, sim.NGSIM_ROUTES, sim.PRESETS["ngsim"], seed=3)
    assert "<vehicle" not in plain and "<stop" not in plain


def test_a_longer_duration_repeats_the_demand_profile_instead_of_an_empty_road() -> None:
    """highd-interaction's demand ends at 300 s (90 s warm-up + 210 s): its own duration keeps
    the profile as given; 420 s repeats it from 300 s on, cut at 510 s, and the routes file then
    has flows there (before, SUMO's road emptied after 300 s whatever --duration said)."""
    import xml.etree.ElementTree as ET
    from dataclasses import replace

    from epn_lightning.sim import simulate as sim

    preset = sim.PRESETS["highd-interaction"]
    windows = [(d.begin, d.end) for d in sim.demand_periods(preset)]
    assert (
        windows == [(d.begin, d.end) for d in preset.demand] == [(0.0, 105.0), (105.0, 210.0), (210.0, 300.0)]
    )
    longer = replace(preset, duration_s=420.0)
    periods = sim.demand_periods(longer)
    assert [(d.begin, d.end) for d in periods][3:] == [(300.0, 405.0), (405.0, 510.0)]
    assert periods[3].vph == preset.demand[0].vph and periods[4].vph == preset.demand[1].vph
    flows = ET.fromstring(sim._routes_xml(sim.HIGHD_TYPES, sim.HIGHD_ROUTES, longer, seed=3)).findall("flow")
    assert max(float(f.attrib["end"]) for f in flows) == 510.0
    assert len({f.attrib["id"] for f in flows}) == len(flows)


def test_sample_readme_says_simulated() -> None:
    text = (SAMPLE / "README.md").read_text()
    assert "SIMULATED" in text and "SUMO" in text
    assert "python -m epn_lightning.sim.simulate --preset all" in text


def test_old_module_path_still_runs_the_simulator(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    """`python -m epn_lightning.data.simulate` (the path before sim/) runs the same main."""
    import runpy
    import sys

    monkeypatch.delitem(sys.modules, "epn_lightning.data.simulate", raising=False)
    monkeypatch.setattr(sys, "argv", ["simulate", "--help"])
    with pytest.raises(SystemExit) as exit_info:
        runpy.run_module("epn_lightning.data.simulate", run_name="__main__")
    assert exit_info.value.code == 0 and "--preset" in capsys.readouterr().out

    from epn_lightning.data import simulate as old
    from epn_lightning.sim import simulate as new

    assert old.main is new.main


# --------------------------------------------------------------------------- regeneration

needs_sumo = pytest.mark.skipif(importlib.util.find_spec("sumo") is None, reason="needs the sim extra")


@pytest.mark.slow
@needs_sumo
def test_regeneration_is_byte_identical_for_a_seed(tmp_path: Path) -> None:
    from epn_lightning.sim.simulate import main

    def run(out: Path, seed: int) -> dict[str, bytes]:
        for preset in ("highd", "ngsim"):
            main(["--preset", preset, "--out", str(out), "--seed", str(seed), "--duration", "20", "--quiet"])
        return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}

    first, second = run(tmp_path / "a", 7), run(tmp_path / "b", 7)
    assert sorted(first) == [
        "highd/01_recordingMeta.csv",
        "highd/01_tracks.csv.gz",
        "highd/01_tracksMeta.csv",
        "ngsim/trajectories-sim.txt.gz",
    ]
    assert first == second
    other = run(tmp_path / "c", 8)
    assert other["ngsim/trajectories-sim.txt.gz"] != first["ngsim/trajectories-sim.txt.gz"]


@pytest.mark.slow
@needs_sumo
def test_eval_preset_is_the_highd_road_with_its_own_seed(tmp_path: Path) -> None:
    """`--preset highd-eval` without --seed is the highD preset simulated with seed 7 (into
    OUT/highd-eval/), so it shares no vehicle with the bundled recording (seed 42)."""
    from epn_lightning.sim.simulate import PRESETS, main

    assert (PRESETS["highd-eval"].seed, PRESETS["highd"].seed) == (7, 42)

    def run(out: Path, *args: str) -> dict[str, bytes]:
        main([*args, "--out", str(out), "--duration", "20", "--quiet"])
        return {p.name: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}

    evaluation = run(tmp_path / "eval", "--preset", "highd-eval")
    assert sorted(evaluation) == ["01_recordingMeta.csv", "01_tracks.csv.gz", "01_tracksMeta.csv"]
    assert (tmp_path / "eval" / "highd-eval" / "01_tracks.csv.gz").is_file()
    assert evaluation == run(tmp_path / "seed7", "--preset", "highd", "--seed", "7")
    assert evaluation["01_tracks.csv.gz"] != run(tmp_path / "seed42", "--preset", "highd")["01_tracks.csv.gz"]


@pytest.mark.slow
@needs_sumo
@pytest.mark.parametrize("preset", ["highd-interaction", "ngsim-interaction"])
def test_interaction_preset_regenerates_the_bundled_files(tmp_path: Path, preset: str) -> None:
    """The full preset (about 30 s of SUMO each) rebuilds the shipped files byte for byte."""
    from epn_lightning.sim.simulate import main

    main(["--preset", preset, "--out", str(tmp_path), "--quiet"])
    made = {p.name: p.read_bytes() for p in sorted((tmp_path / preset).iterdir())}
    shipped = {p.name: p.read_bytes() for p in sorted((SAMPLE / preset).iterdir())}
    assert sorted(made) == sorted(shipped) and len(made) in (1, 3)
    assert made == shipped
