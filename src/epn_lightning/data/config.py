"""Preprocessing settings: every number that shapes a sample, with the paper's defaults.

The datamodules receive these from `conf/data/*.yaml` (`data.preprocess`); the cache key hashes
all of them, so a changed setting never reuses a stale cache.
"""

from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from epn_lightning.conf_path import yaml_defaults
from epn_lightning.errors import ConfigValueError
from epn_lightning.units import FT_TO_M

_PRE = yaml_defaults("data/_base.yaml", "preprocess")
"""The preprocessing defaults: conf/data/_base.yaml `preprocess` (the one place they are written)."""
_GRID = _PRE["grid"]


@dataclass(frozen=True)
class GridConfig:
    """Target-centred neighbour grid A_nei (paper §III): rows along travel, cols across."""

    kind: Literal["metric", "lane"] = _GRID["kind"]  # "lane": CS-LSTM's 13 x 3 grid, cols = lanes
    rows: int = _GRID["rows"]  # longitudinal cells
    cols: int = _GRID["cols"]  # lateral cells (kind=lane: 3 = left lane, own lane, right lane)
    cell_length_ft: float = _GRID["cell_length_ft"]  # longitudinal cell size
    cell_width_ft: float = _GRID["cell_width_ft"]  # lateral cell size (ignored for kind=lane)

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
    history_steps: int = _PRE["history_steps"]  # T_h: points up to and including t, at sample_rate_hz
    future_steps: int = _PRE["future_steps"]  # T_f: points t+1 .. t+T_f
    sample_rate_hz: float = _PRE["sample_rate_hz"]  # every recording is downsampled to this rate
    target_area_length_ft: float = _PRE["target_area_length_ft"]  # A_tar around the ego, longitudinal extent
    target_area_width_ft: float = _PRE["target_area_width_ft"]  # A_tar lateral extent
    max_targets: int = _PRE["max_targets"]  # per ego: ahead + behind in its lane, up to 3 per adjacent lane
    max_targets_adjacent_lane: int = _PRE["max_targets_adjacent_lane"]
    grid: GridConfig = field(default_factory=GridConfig)
    kinematics: Literal["raw", "smoothed"] = _PRE["kinematics"]  # smoothed: Savitzky-Golay on positions
    savgol_window: int = _PRE["savgol_window"]  # samples at the raw frame rate (odd)
    savgol_order: int = _PRE["savgol_order"]
    lane_change_window_s: float = _PRE["lane_change_window_s"]  # lateral label: lane change within +-4 s of t
    brake_ratio: float = _PRE["brake_ratio"]  # braking: mean future speed < ratio x mean past speed
    brake_past_s: float = _PRE["brake_past_s"]
    brake_future_s: float = _PRE["brake_future_s"]
    split: tuple[float, float, float] = tuple(_PRE["split"])  # train : val : test
    split_seed: int = _PRE["split_seed"]
    split_by: Literal["vehicle", "time"] = _PRE["split_by"]  # vehicle: by target id (paper); time: blocks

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
