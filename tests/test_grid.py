import numpy as np

from epn_lightning.data.config import GridConfig
from epn_lightning.data.grid import grid_cells, grid_half_extent_m
from epn_lightning.units import FT_TO_M

METRIC = GridConfig()
LANE = GridConfig(kind="lane", rows=13, cols=3, cell_length_ft=15.0)


def test_metric_cell_of_known_offset() -> None:
    # dy = +10 ft: row floor((10 + 100) / 8) = 13; dx = +7 ft: col floor((7 + 17.5) / 7) = 3
    cell, inside = grid_cells(np.array([7 * FT_TO_M]), np.array([10 * FT_TO_M]), np.array([0]), METRIC)
    assert inside.tolist() == [True]
    assert cell.tolist() == [13 * 5 + 3]


def test_target_position_is_the_centre_cell() -> None:
    cell, _ = grid_cells(np.zeros(1), np.zeros(1), np.zeros(1, int), METRIC)
    assert cell.tolist() == [METRIC.centre_cell] == [62]


def test_corners_and_outside() -> None:
    # just inside the rear-left corner is cell 0; +100 ft lies outside (cells are [lo, hi)); -101 ft too
    dy = np.array([-99.9, 99.9, 100.0, -101.0, 0.0]) * FT_TO_M
    dx = np.array([-17.4, 17.4, 0.0, 0.0, 18.0]) * FT_TO_M
    cell, inside = grid_cells(dx, dy, np.zeros(5, int), METRIC)
    assert inside.tolist() == [True, True, False, False, False]
    assert cell[:2].tolist() == [0, 24 * 5 + 4]


def test_clip_moves_outside_offsets_to_the_border() -> None:
    dy = np.array([100.0, -150.0]) * FT_TO_M
    dx = np.array([0.0, 30.0]) * FT_TO_M
    cell, inside = grid_cells(dx, dy, np.zeros(2, int), METRIC, clip=True)
    assert inside.all()
    assert cell.tolist() == [24 * 5 + 2, 0 * 5 + 4]


def test_lane_grid_columns_are_lane_offsets() -> None:
    # lane grid: row floor((dy + 97.5 ft) / 15 ft); col = dlane + 1, lateral metres ignored
    dy = np.array([0.0, 0.0, 20.0, 0.0]) * FT_TO_M
    dx = np.array([-50.0, 0.0, 50.0, 0.0])
    dlane = np.array([-1, 1, 0, 2])
    cell, inside = grid_cells(dx, dy, dlane, LANE)
    assert inside.tolist() == [True, True, True, False]
    assert cell[:3].tolist() == [6 * 3 + 0, 6 * 3 + 2, 7 * 3 + 1]
    assert LANE.centre_cell == 19


def test_half_extent() -> None:
    half_len, half_wid = grid_half_extent_m(METRIC)
    assert np.isclose(half_len, 100 * FT_TO_M) and np.isclose(half_wid, 17.5 * FT_TO_M)
    assert grid_half_extent_m(LANE)[1] == np.inf
