"""Target-centred neighbour grid A_nei: the one place where grid cells are computed.

A cell is the flat index `row * cols + col`; row 0 is the rearmost row, col 0 the leftmost
column. Metric grid (paper §III): rows along travel of `cell_length`, cols across of
`cell_width`, centred on the target. Lane grid (CS-LSTM): rows as above, col = lane offset + 1.
"""

import numpy as np

from epn_lightning.data.config import GridConfig


def grid_rows_cols(
    dx: np.ndarray, dy: np.ndarray, dlane: np.ndarray, grid: GridConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Unclipped (row, col) of offsets from the target (metres, lanes); may lie outside the grid."""
    half_length = grid.rows * grid.cell_length_m / 2.0
    row = np.floor((np.asarray(dy, dtype=np.float64) + half_length) / grid.cell_length_m).astype(np.int64)
    if grid.kind == "lane":
        col = np.asarray(dlane, dtype=np.int64) + grid.cols // 2
    else:
        half_width = grid.cols * grid.cell_width_m / 2.0
        col = np.floor((np.asarray(dx, dtype=np.float64) + half_width) / grid.cell_width_m).astype(np.int64)
    return row, col


def grid_cells(
    dx: np.ndarray, dy: np.ndarray, dlane: np.ndarray, grid: GridConfig, clip: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Flat cells (n,) int64 and `inside` (n,) bool of offsets (target -> other vehicle).

    `dx`, `dy` in metres (lateral, longitudinal), `dlane` = other lane - target lane.
    With `clip`, offsets outside are moved to the nearest border cell and `inside` is all True.
    """
    row, col = grid_rows_cols(dx, dy, dlane, grid)
    if clip:
        row = np.clip(row, 0, grid.rows - 1)
        col = np.clip(col, 0, grid.cols - 1)
    inside = (row >= 0) & (row < grid.rows) & (col >= 0) & (col < grid.cols)
    return row * grid.cols + col, inside


def grid_half_extent_m(grid: GridConfig) -> tuple[float, float]:
    """(longitudinal, lateral) half extent of the grid in metres; lateral is inf for lane grids."""
    half_length = grid.rows * grid.cell_length_m / 2.0
    half_width = np.inf if grid.kind == "lane" else grid.cols * grid.cell_width_m / 2.0
    return half_length, float(half_width)
