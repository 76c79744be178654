"""Preprocessing settings: every number that shapes a sample, with the paper's defaults.

The datamodules receive these from `conf/data/*.yaml` (`data.preprocess`); the cache key hashes
all of them, so a changed setting never reuses a stale cache.
"""

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from epn_lightning.errors import ConfigValueError
from epn_lightning.units import FT_TO_M


@dataclass(frozen=True)
class GridConfig:
    """Target-centred neighbour grid A_nei (paper §III): rows along travel, cols across."""

    kind: Literal["metric", "lane"] = "metric"  # "lane": CS-LSTM's 13 x 3 grid, cols = lanes
    rows: int = 25  # longitudinal cells
    cols: int = 5  # lateral cells (kind=lane: 3 = left lane, own lane, right lane)
    cell_length_ft: float = 8.0  # longitudinal cell size
    cell_width_ft: float = 7.0  # lateral cell size (ignored for kind=lane)

    @property
    def cell_length_m(self) -> float:
        return self.cell_length_ft * FT_TO_M

    @property
    def cell_width_m(self) -> float:
        return self.cell_width_ft * FT_TO_M

    @property
    def num_cells(self) -> int:
        return self.rows * self.cols

    @property
    def centre_cell(self) -> int:
        return (self.rows // 2) * self.cols + self.cols // 2


@dataclass(frozen=True)
class PreprocessConfig:
    history_steps: int = 15  # T_h: points up to and including t, at sample_rate_hz
    future_steps: int = 25  # T_f: points t+1 .. t+T_f
    sample_rate_hz: float = 5.0  # every recording is downsampled to this rate
    target_area_length_ft: float = 200.0  # A_tar around the ego, longitudinal extent
    target_area_width_ft: float = 35.0  # A_tar lateral extent
    max_targets: int = 8  # per ego: ahead + behind in its lane, up to 3 per adjacent lane
    max_targets_adjacent_lane: int = 3
    grid: GridConfig = field(default_factory=GridConfig)
    kinematics: Literal["raw", "smoothed"] = "raw"  # smoothed: Savitzky-Golay on positions
    savgol_window: int = 15  # samples at the raw frame rate (odd)
    savgol_order: int = 3
    lane_change_window_s: float = 4.0  # lateral label: lane change within +-4 s of t
    brake_ratio: float = 0.8  # braking: mean future speed < ratio x mean past speed
    brake_past_s: float = 3.0
    brake_future_s: float = 5.0
    split: tuple[float, float, float] = (0.7, 0.1, 0.2)  # train : val : test
    split_seed: int = 0
    split_by: Literal["vehicle", "time"] = "vehicle"  # vehicle: by target id (paper); time: blocks

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "PreprocessConfig":
        """Build from a plain mapping (e.g. an OmegaConf container); unknown keys raise."""
        values = dict(values)
        grid = GridConfig(**dict(values.pop("grid", {}) or {}))
        if "split" in values:
            values["split"] = tuple(float(v) for v in values["split"])
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigValueError(
                f"data.preprocess.{unknown[0]}",
                "a known preprocessing setting",
                unknown[0],
                hint=f"known settings: {', '.join(sorted(known))}",
            )
        return cls(grid=grid, **values)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def target_area_length_m(self) -> float:
        return self.target_area_length_ft * FT_TO_M

    @property
    def target_area_width_m(self) -> float:
        return self.target_area_width_ft * FT_TO_M
