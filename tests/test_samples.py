import numpy as np
import pytest
import torch
from scipy.signal import savgol_filter

from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.errors import DataFormatError
from epn_lightning.data.kinematics import downsample_step, savgol_segments, smoothed_kinematics
from epn_lightning.data.samples import build_arrays, pairs_within
from epn_lightning.data.split import SPLIT_NAMES, vehicle_split
from epn_lightning.testing import scene_recording, synthetic_recording
from epn_lightning.units import FT_TO_M

CFG = PreprocessConfig()


def sample_table(arrays: dict[str, np.ndarray]) -> set[tuple[int, int, int]]:
    """{(frame, target id, ego id)} of every sample."""
    tgt, ego = arrays["smp_target"], arrays["smp_ego"]
    frames, tid, eid = arrays["row_frame"][tgt], arrays["row_vehicle"][tgt], arrays["row_vehicle"][ego]
    return {(int(f), int(t), int(e)) for f, t, e in zip(frames, tid, eid, strict=True)}


def test_downsample_step() -> None:
    assert downsample_step(10.0, 5.0) == 2
    assert downsample_step(25.0, 5.0) == 5
    with pytest.raises(
        DataFormatError, match="rec.txt: expected a frame rate .* integer multiple .* 5, found '12 Hz'"
    ):
        downsample_step(12.0, 5.0, "rec.txt")


def test_savgol_segments_equal_scipy_per_run() -> None:
    values = np.random.default_rng(1).normal(size=80)
    starts, ends = np.array([0, 30, 35]), np.array([30, 35, 80])
    out = savgol_segments(values, starts, ends, window=15, order=3)
    np.testing.assert_allclose(out[:30], savgol_filter(values[:30], 15, 3), atol=1e-12)
    np.testing.assert_array_equal(out[30:35], values[30:35])  # shorter than the window
    np.testing.assert_allclose(out[35:], savgol_filter(values[35:], 15, 3), atol=1e-12)


def test_smoothed_kinematics_of_constant_acceleration() -> None:
    # y = 10 t + 0.5 * 2 t^2 -> speed 10 + 2 t, accel 2 (exact for cubic-preserving SG + central diff)
    rec = scene_recording([(1, 1, 0.0, 0.0)], 1, 100)
    tracks = rec.tracks.copy()
    t = (tracks["frame"].to_numpy() - 1) / 10.0
    tracks["y"] = 10 * t + t**2
    x, y, speed, accel = smoothed_kinematics(tracks, 10.0, 15, 3)
    np.testing.assert_allclose(y, 10 * t + t**2, atol=1e-9)
    np.testing.assert_allclose(speed[1:-1], (10 + 2 * t)[1:-1], atol=1e-9)
    np.testing.assert_allclose(accel[2:-2], 2.0, atol=1e-9)


def test_samples_are_cut_at_the_computed_frames() -> None:
    # frames 1..100 at 10 Hz -> 5 Hz rows at frames 2, 4, ..., 100 (k = 0..49, frame = 2k + 2).
    # Target: k >= 14 (15 history points) and k <= 49 - 25 -> frames 30, 32, ..., 50.
    rec = scene_recording([(1, 2, 0.0, 0.0), (2, 2, 0.0, 20.0)], 1, 100)
    arrays = build_arrays([rec], CFG)
    expected = {(f, t, e) for f in range(30, 51, 2) for t, e in ((1, 2), (2, 1))}
    assert sample_table(arrays) == expected
    assert arrays["row_frame"][:3].tolist() == [2, 4, 6]


def test_a_gap_splits_the_track() -> None:
    rec = scene_recording([(1, 2, 0.0, 0.0)], 1, 160)
    rec = type(rec)(rec.name, rec.frame_rate, rec.tracks[(rec.tracks.frame <= 60) | (rec.tracks.frame > 80)])
    arrays = build_arrays([rec], CFG)
    frames = arrays["row_frame"]
    first_after_gap = int(np.flatnonzero(frames == 82)[0])
    assert first_after_gap == 30  # frames 2..60 are rows 0..29
    assert arrays["row_track_start"][first_after_gap] == first_after_gap
    assert arrays["row_track_end"][0] == 29 and arrays["row_track_end"][-1] == 69


def target_rule_scene() -> list[tuple[int, int, float, float]]:
    # ego 1 in lane 2 (x = 0); lane 1 at x = -3.6, lane 3 at +3.6, lane 4 at +7.2 (outside A_tar)
    return [
        (1, 2, 0.0, 0.0),
        (2, 2, 0.0, 10.0),  # nearest ahead in own lane
        (3, 2, 0.0, 20.0),
        (4, 2, 0.0, -11.0),  # nearest behind
        (5, 2, 0.0, -20.0),
        (6, 1, -3.6, 5.0),  # left lane: 3 nearest of 6, 7, 8, 9
        (7, 1, -3.6, -8.0),
        (8, 1, -3.6, 12.0),
        (9, 1, -3.6, 25.0),
        (10, 3, 3.6, 3.0),
        (11, 3, 3.6, -4.0),
        (12, 4, 7.2, 2.0),  # not adjacent
        (13, 2, 0.0, 40.0),  # beyond 100 ft
    ]


def targets_of(arrays: dict[str, np.ndarray], ego: int, frame: int) -> set[int]:
    return {t for f, t, e in sample_table(arrays) if e == ego and f == frame}


def test_target_rule_ahead_behind_and_three_per_adjacent_lane() -> None:
    arrays = build_arrays([scene_recording(target_rule_scene())], CFG)
    assert targets_of(arrays, 1, 40) == {2, 4, 6, 7, 8, 10, 11}
    assert all(t != e for _, t, e in sample_table(arrays))


def test_max_targets_keeps_the_nearest() -> None:
    # distances: 10 -> 4.69, 11 -> 5.38, 6 -> 6.16, 7 -> 8.77, 2 -> 10.0, 4 -> 11.0, 8 -> 12.5
    cfg = PreprocessConfig(max_targets=5)
    arrays = build_arrays([scene_recording(target_rule_scene())], cfg)
    assert targets_of(arrays, 1, 40) == {10, 11, 6, 7, 2}


GRID_SCENE = [
    (1, 2, 0.0, 0.0),  # target T
    (2, 3, 3.6, 10 * FT_TO_M),  # ego E: dy = +10 ft -> row 13, dx = 3.6 m -> col floor(4.19) = 4
    (3, 2, 0.3, 0.5),  # in the centre cell: dropped
    (4, 2, 0.0, -5.0),  # row floor(10.45) = 10, col 2
    (5, 2, 0.2, -5.5),  # same cell 52, farther: dropped
]


def grid_batch():
    arrays = build_arrays([scene_recording(GRID_SCENE)], CFG)
    tgt, ego = arrays["smp_target"], arrays["smp_ego"]
    veh, frame = arrays["row_vehicle"], arrays["row_frame"]
    sample = np.flatnonzero((veh[tgt] == 1) & (veh[ego] == 2) & (frame[tgt] == 40))
    assert sample.shape == (1,)
    return TrajectoryDataset(arrays, "train", sample_ids=sample)[0]


def test_neighbours_ego_included_centre_empty_nearest_per_cell() -> None:
    batch = grid_batch()
    cells = batch.nbr_cell.tolist()
    assert sorted(cells) == [52, 69]
    assert CFG.grid.centre_cell not in cells
    ego_nbr = cells.index(69)
    # E relative to T at t: x = 3.6, y = 10 ft - 2 m per step back in time (both at 10 m/s)
    steps_back = np.arange(14, -1, -1)
    np.testing.assert_allclose(batch.nbr_hist[ego_nbr, :, 0].numpy(), 3.6, atol=1e-5)
    np.testing.assert_allclose(
        batch.nbr_hist[ego_nbr, :, 1].numpy(), 10 * FT_TO_M - 2.0 * steps_back, atol=1e-5
    )
    np.testing.assert_allclose(batch.hist[0, :, 1].numpy(), -2.0 * steps_back, atol=1e-5)
    np.testing.assert_allclose(batch.nbr_hist[cells.index(52), -1].numpy(), [0.0, -5.0], atol=1e-5)
    assert batch.nbr_valid.all()


def test_ego_cell_and_plan() -> None:
    batch = grid_batch()
    assert batch.ego_cell.tolist() == [13 * 5 + 4]
    k = np.arange(1, 26)
    np.testing.assert_allclose(batch.plan[0, :, 0].numpy(), 3.6, atol=1e-5)
    np.testing.assert_allclose(batch.plan[0, :, 1].numpy(), 10 * FT_TO_M + 2.0 * k, atol=1e-4)
    np.testing.assert_allclose(batch.fut[0, :, 1].numpy(), 2.0 * k, atol=1e-4)
    assert batch.hist[0, -1].abs().max() == 0


def test_lane_grid_columns_in_samples() -> None:
    cfg = PreprocessConfig.from_dict(
        {"grid": {"kind": "lane", "rows": 13, "cols": 3, "cell_length_ft": 15.0}}
    )
    arrays = build_arrays([scene_recording(GRID_SCENE)], cfg)
    tgt, ego = arrays["smp_target"], arrays["smp_ego"]
    veh, frame = arrays["row_vehicle"], arrays["row_frame"]
    sample = np.flatnonzero((veh[tgt] == 1) & (veh[ego] == 2) & (frame[tgt] == 40))
    batch = TrajectoryDataset(arrays, "train", sample_ids=sample)[0]
    # ego: lane 3 vs 2 -> col 2; dy = 10 ft -> row floor((10 + 97.5) / 15) = 7 -> cell 23
    # vehicles 3 (dy 0.5 m, row 6 col 1 = centre 19) dropped; 4 and 5 share row floor(5.77) = 5, col 1
    assert batch.ego_cell.tolist() == [23]
    assert sorted(batch.nbr_cell.tolist()) == [16, 23]


def test_pairs_within_match_brute_force() -> None:
    rng = np.random.default_rng(3)
    time, x, y = rng.integers(0, 4, 60), rng.uniform(0, 10, 60), rng.uniform(0, 50, 60)
    i, j = pairs_within(time, x, y, 5.0, 3.0)
    ii, jj = np.meshgrid(np.arange(60), np.arange(60), indexing="ij")
    mask = (time[ii] == time[jj]) & (ii != jj) & (np.abs(x[jj] - x[ii]) <= 3) & (np.abs(y[jj] - y[ii]) <= 5)
    assert set(zip(i.tolist(), j.tolist(), strict=True)) == set(zip(ii[mask], jj[mask], strict=True))


def test_vehicle_split_fractions_and_determinism() -> None:
    vehicle = np.repeat(np.arange(100, 200), 3)
    split = vehicle_split(vehicle, (0.7, 0.1, 0.2), seed=0, recording_name="r")
    per_vehicle = split.reshape(100, 3)
    assert (per_vehicle == per_vehicle[:, :1]).all()
    assert np.bincount(per_vehicle[:, 0], minlength=3).tolist() == [70, 10, 20]
    np.testing.assert_array_equal(split, vehicle_split(vehicle, (0.7, 0.1, 0.2), 0, "r"))
    assert not np.array_equal(split, vehicle_split(vehicle, (0.7, 0.1, 0.2), 1, "r"))


def test_splits_have_disjoint_target_vehicles() -> None:
    recs = [synthetic_recording(120, 120.0, seed=s, name=f"r{s}") for s in (0, 1)]
    arrays = build_arrays(recs, CFG)
    tgt = arrays["smp_target"]
    key = arrays["row_recording"][tgt].astype(np.int64) * 10_000 + arrays["row_vehicle"][tgt]
    groups = [set(key[arrays["smp_split"] == i].tolist()) for i in range(len(SPLIT_NAMES))]
    assert all(groups)
    assert not (groups[0] & groups[1]) and not (groups[0] & groups[2]) and not (groups[1] & groups[2])


def ego_sample(cfg: PreprocessConfig, scene: list[tuple[int, int, float, float]]):
    """The batch of the sample (target 1, ego 2) at frame 40 of `scene`, and the recording."""
    rec = scene_recording(scene)
    arrays = build_arrays([rec], cfg)
    tgt, ego = arrays["smp_target"], arrays["smp_ego"]
    veh, frame = arrays["row_vehicle"], arrays["row_frame"]
    sample = np.flatnonzero((veh[tgt] == 1) & (veh[ego] == 2) & (frame[tgt] == 40))
    assert sample.shape == (1,)
    return TrajectoryDataset(arrays, "train", sample_ids=sample)[0], rec


def recorded_ego_history(rec, frame: int = 40) -> np.ndarray:
    """(15, 2) vehicle 2's positions at the 5 Hz steps up to `frame` (10 Hz frames, every 2nd),
    minus vehicle 1's position at `frame`, straight from the recording's track table."""
    tracks = rec.tracks.set_index(["vehicle_id", "frame"])[["x", "y"]]
    frames = [frame - 2 * steps for steps in range(14, -1, -1)]
    return tracks.loc[[(2, f) for f in frames]].to_numpy() - tracks.loc[(1, frame)].to_numpy()


def test_ego_history_when_the_ego_is_not_the_nearest_in_its_cell() -> None:
    """T (vehicle 1, lane 2) at the origin; E (2) and V (3) both in lane 3 at dx 3.6 m, E at
    dy 13.0 m and V at 11.2 m: both in row floor((dy + 100 ft) / 8 ft) = 17, col 4. The grid keeps
    V, the nearer; the batch's ego history is E's own track (10 m/s: 2 m per 5 Hz step), where
    the grid lookup `nbr_hist[nbr_cell == ego_cell]` returned V's."""
    scene = [(1, 2, 0.0, 0.0), (2, 3, 3.6, 13.0), (3, 3, 3.6, 11.2)]
    batch, rec = ego_sample(CFG, scene)
    assert batch.ego_cell.tolist() == [17 * 5 + 4]
    steps_back = np.arange(14, -1, -1)
    expected = np.stack([np.full(15, 3.6), 13.0 - 2.0 * steps_back], axis=1)
    np.testing.assert_allclose(recorded_ego_history(rec), expected, atol=1e-9)  # the hand numbers
    np.testing.assert_allclose(batch.ego_hist[0].numpy(), expected, atol=1e-5)
    (grid_lookup,) = batch.nbr_hist[batch.nbr_cell == batch.ego_cell[0]]  # what the figures used
    np.testing.assert_allclose(grid_lookup[-1].numpy(), [3.6, 11.2], atol=1e-5)  # V, not E


def test_ego_history_when_the_ego_sits_in_a_clipped_cell() -> None:
    """Lane grid 13 x 3 of 15 ft rows (half length 97.5 ft = 29.72 m): E at dy 30.0 m is inside
    A_tar (100 ft) but outside the grid, so its cell is clipped to the front row (12 * 3 + 2) and
    it has no grid entry; V at dy 26.0 m (row floor(55.7 / 4.57) = 12) is the grid's vehicle of
    that cell. The batch's ego history is still E's own track."""
    cfg = PreprocessConfig.from_dict(
        {"grid": {"kind": "lane", "rows": 13, "cols": 3, "cell_length_ft": 15.0}}
    )
    scene = [(1, 2, 0.0, 0.0), (2, 3, 3.6, 30.0), (3, 3, 3.6, 26.0)]
    batch, rec = ego_sample(cfg, scene)
    assert batch.ego_cell.tolist() == [12 * 3 + 2]
    steps_back = np.arange(14, -1, -1)
    expected = np.stack([np.full(15, 3.6), 30.0 - 2.0 * steps_back], axis=1)
    np.testing.assert_allclose(recorded_ego_history(rec), expected, atol=1e-9)
    np.testing.assert_allclose(batch.ego_hist[0].numpy(), expected, atol=1e-5)
    assert not torch.isclose(batch.nbr_hist[:, -1, 1], torch.tensor(30.0)).any()  # E is not in the grid
    (grid_lookup,) = batch.nbr_hist[batch.nbr_cell == batch.ego_cell[0]]
    np.testing.assert_allclose(grid_lookup[-1].numpy(), [3.6, 26.0], atol=1e-5)
