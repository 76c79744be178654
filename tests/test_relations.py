"""The target's relation to the ego (follower / leader / side / other), by hand."""

import numpy as np

from epn_lightning.data.config import PreprocessConfig
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.relations import FOLLOWER, LEADER, OTHER, SIDE, ego_relations
from epn_lightning.data.samples import build_arrays
from epn_lightning.testing import scene_recording


def test_relations_of_hand_made_rows() -> None:
    """Rows 0..3 in lane 2 at y = 0, 10, 30, 50; row 4 in lane 3 at y = 10; row 5 in lane 4.
    Ego row 1: row 0 is directly behind (follower), row 2 directly ahead (leader), row 3 ahead
    but behind row 2 (other), row 4 in the next lane (side), row 5 two lanes away (other)."""
    pos = np.array([[0, 0], [0, 10], [0, 30], [0, 50], [3.5, 10], [7, 12]], dtype=np.float64)
    lane = np.array([2, 2, 2, 2, 3, 4])
    centre, other = np.nonzero(~np.eye(6, dtype=bool))  # every ordered pair of distinct rows
    ego = np.full(5, 1)
    target = np.array([0, 2, 3, 4, 5])
    got = ego_relations(ego, target, centre, other, pos, lane)
    assert got.tolist() == [FOLLOWER, LEADER, OTHER, SIDE, OTHER]


def test_samples_and_batches_carry_the_relation() -> None:
    """Lane 2: vehicles 1 (y 0), 2 (y 20), 3 (y 40); vehicle 4 in lane 3 at y 20. Every sample's
    relation follows from the layout; the batch carries it and the ego's history and speed."""
    rec = scene_recording([(1, 2, 0.0, 0.0), (2, 2, 0.0, 20.0), (3, 2, 0.0, 40.0), (4, 3, 3.5, 20.0)])
    arrays = build_arrays([rec], PreprocessConfig())
    vehicle = arrays["row_vehicle"]
    expected = {
        (1, 2): LEADER,  # ego 1 directly behind target 2
        (2, 1): FOLLOWER,  # ego 2 directly ahead of target 1
        (2, 3): LEADER,
        (3, 2): FOLLOWER,
        (2, 4): SIDE,
        (4, 2): SIDE,
    }
    pairs = zip(
        vehicle[arrays["smp_ego"]], vehicle[arrays["smp_target"]], arrays["smp_relation"], strict=True
    )
    seen = {}
    for ego, target, relation in pairs:
        seen[(int(ego), int(target))] = int(relation)
    for pair, relation in expected.items():
        assert seen[pair] == relation, pair
    ds = TrajectoryDataset(arrays, "train", sample_ids=np.arange(arrays["smp_target"].shape[0]))
    batch = ds.__getitems__(list(range(len(ds))))
    assert batch.relation.tolist() == arrays["smp_relation"].astype(int).tolist()
    # The scene drives at 10 m/s along +y: ego history steps are 2 m apart, ending at the ego's
    # offset from the target at t; the ego speed is 10 m/s.
    ego_offset = arrays["row_pos"][arrays["smp_ego"]] - arrays["row_pos"][arrays["smp_target"]]  # (S, 2)
    np.testing.assert_allclose(batch.ego_hist[:, -1].numpy(), ego_offset, atol=1e-5)
    full = batch.ego_hist[:, 0, 1] != batch.ego_hist[:, 1, 1]  # egos observed for the whole history
    np.testing.assert_allclose(np.diff(batch.ego_hist[full][..., 1].numpy(), axis=1), 2.0, atol=1e-4)
    np.testing.assert_allclose(batch.ego_speed.numpy(), 10.0)
