"""The counterfactual shift ratio and its interval over resampled scenes (metrics/shift_interval.py)."""

import numpy as np
import pytest

from epn_lightning.metrics.shift_interval import shift_ratio, shift_ratio_interval


def test_the_ratio_is_the_shift_error_over_the_no_reaction_error() -> None:
    true = np.array([-3.0, 4.0], dtype=np.float32)
    predicted = np.array([-3.0, 1.0], dtype=np.float32)
    # RMS(error) = sqrt((0 + 9) / 2), RMS(true) = sqrt((9 + 16) / 2): ratio sqrt(9 / 25) = 0.6
    assert shift_ratio(true, predicted) == pytest.approx(0.6)
    assert shift_ratio(np.zeros(3), np.ones(3)) is None  # nothing reacted: no ratio
    assert shift_ratio(np.zeros(0), np.zeros(0)) is None


def test_two_scenes_give_the_interval_worked_out_by_hand() -> None:
    """Scene 7: error^2 1, true^2 1; scene 9: error 0, true^2 1. Two scenes drawn with
    replacement are (7, 7) with probability 1/4 (ratio 1), (7, 9) with 1/2 (sqrt(1/2)) and
    (9, 9) with 1/4 (0): the 2.5 and 97.5 percentiles of the resampled ratios are 0 and 1."""
    true = np.array([1.0, 1.0])
    predicted = np.array([2.0, 1.0])
    scene = np.array([7, 9])
    assert shift_ratio(true, predicted) == pytest.approx(np.sqrt(0.5))
    assert shift_ratio_interval(true, predicted, scene) == (0.0, 1.0)


def test_a_scenes_pairs_are_drawn_together() -> None:
    """Every pair's prediction is 0.9 of its true shift, so every resample of scenes (of one or
    two pairs) has ratio 0.1: the interval is [0.1, 0.1]. With one scene predicted exactly and
    the other not at all, the resamples span 0 to 1."""
    true = np.array([-10.0, -20.0, -5.0, -30.0, -12.0])
    scene = np.array([1, 1, 2, 3, 3])
    low, high = shift_ratio_interval(true, 0.9 * true, scene)
    assert low == pytest.approx(0.1) and high == pytest.approx(0.1)
    perfect = np.array([-10.0, -20.0])  # scene 1 exact, scene 2 missed completely
    low, high = shift_ratio_interval(perfect, np.array([-10.0, 0.0]), np.array([1, 2]))
    assert (low, high) == pytest.approx((0.0, 1.0))


def test_the_interval_is_reproducible_and_brackets_the_ratio() -> None:
    rng = np.random.default_rng(5)
    true = rng.normal(-20.0, 5.0, 60)
    predicted = true + rng.normal(0.0, 3.0, 60)
    scene = np.repeat(np.arange(20), 3)
    first = shift_ratio_interval(true, predicted, scene)
    assert first == shift_ratio_interval(true, predicted, scene)
    assert first is not None
    assert first[0] < shift_ratio(true, predicted) < first[1]
    wider = shift_ratio_interval(true, predicted, scene, level=0.99)
    assert wider is not None and wider[0] <= first[0] and wider[1] >= first[1]


def test_one_scene_or_no_reaction_has_no_interval() -> None:
    assert shift_ratio_interval(np.array([-5.0, -6.0]), np.array([-5.0, -5.0]), np.array([3, 3])) is None
    assert shift_ratio_interval(np.zeros(4), np.ones(4), np.arange(4)) is None


def test_each_relation_gets_the_ratio_of_its_own_pairs() -> None:
    """add_shift_ratios on an intervention's pairs: followers in scenes 1 and 2 (errors 1 and 0
    of true shifts -2 and -2: ratio sqrt(1 / 8)), a leader that did not move (no ratio), and all
    pairs together (the same errors over true^2 8: the same ratio)."""
    from epn_lightning.counterfactual_eval import add_shift_ratios
    from epn_lightning.data.relations import RELATION_NAMES

    follower, leader = RELATION_NAMES.index("follower"), RELATION_NAMES.index("leader")
    block = {"by_relation": {name: {} for name in RELATION_NAMES}}
    add_shift_ratios(
        block,
        np.array([follower, follower, leader]),
        np.array([-2.0, -2.0, 0.0], dtype=np.float32),
        np.array([-3.0, -2.0, 0.0], dtype=np.float32),
        np.array([1, 2, 2]),
    )
    assert block["shift_ratio"] == pytest.approx(np.sqrt(1 / 8))
    assert block["by_relation"]["follower"]["shift_ratio"] == pytest.approx(np.sqrt(1 / 8))
    # two scenes: (1, 1) ratio sqrt(2/8), (1, 2) sqrt(1/8), (2, 2) 0
    assert block["by_relation"]["follower"]["shift_ratio_ci95"] == pytest.approx({"low": 0.0, "high": 0.5})
    assert block["by_relation"]["leader"] == {"shift_ratio": None, "shift_ratio_ci95": None}
    assert block["by_relation"]["side"]["shift_ratio"] is None


def test_a_test_pass_logs_the_ratios_with_their_intervals() -> None:
    """report.counterfactual.ratio_table, which testpass.metrics_tables appends on a counterfactual
    root: one row per intervention, a relation without a ratio a dash."""
    from epn_lightning.report.cells import DASH
    from epn_lightning.report.counterfactual import ratio_table
    from epn_lightning.testpass import metrics_tables

    def group(ratio: float | None, low: float = 0.0, high: float = 0.0) -> dict:
        return {
            "shift_ratio": ratio,
            "shift_ratio_ci95": None if ratio is None else {"low": low, "high": high},
        }

    relations = {
        "follower": group(0.1534, 0.0801, 0.2232),
        "leader": group(1.0, 1.0, 1.0),
        "side": group(None),
    }
    relations["other"] = {"shift_ratio": 0.5, "shift_ratio_ci95": None}  # one scene: no interval
    payload = {
        "model": "epn",
        "counterfactual": {
            "root": "cf",
            "horizon": "5s",
            "interventions": {"brake": {"by_relation": relations}},
        },
    }
    table = ratio_table(payload)
    assert "| intervention | follower | leader | side | other |" in table
    assert f"| brake | 0.153 [0.080, 0.223] | 1.000 [1.000, 1.000] | {DASH} | 0.500 |" in table
    horizons = {f"{h}s": 1.0 for h in range(1, 6)}
    plain = {
        "protocol": "best-of-6",
        "k": 6,
        "samples": 3,
        "miss_rate": 0.5,
        "rmse": horizons,
        "ade": horizons,
        "fde": horizons,
    }
    assert "0.153 [0.080" not in metrics_tables(plain)
    assert metrics_tables({**plain, **payload}).endswith(table)
