"""`data.preprocess` from a config: coerced into a PreprocessConfig (`as_preprocess_config`) and
checked before any work starts (`validate_preprocess`). This module imports neither torch nor
Lightning."""

from typing import Any

from omegaconf import DictConfig, OmegaConf

from epn_lightning.data.config import PreprocessConfig
from epn_lightning.errors import ConfigValueError


def as_preprocess_config(value: dict[str, Any] | DictConfig | PreprocessConfig | None) -> PreprocessConfig:
    """A PreprocessConfig from a config object, a mapping (unknown keys raise) or None (defaults)."""
    if value is None:
        return PreprocessConfig()
    if isinstance(value, PreprocessConfig):
        return value
    if isinstance(value, DictConfig):
        value = OmegaConf.to_container(value, resolve=True)  # type: ignore[assignment]
    return PreprocessConfig.from_dict(dict(value))  # type: ignore[arg-type]


def validate_preprocess(cfg: PreprocessConfig) -> PreprocessConfig:
    """Reject settings that cannot produce samples, before any work starts (ConfigValueError
    naming the first bad key; the others, if any, in its hint)."""
    problems: list[tuple[str, str, object]] = []  # (key under data.preprocess, expected, found)
    if cfg.kinematics not in ("raw", "smoothed"):
        problems.append(("kinematics", "'raw' or 'smoothed'", cfg.kinematics))
    if cfg.grid.kind not in ("metric", "lane"):
        problems.append(("grid.kind", "'metric' or 'lane'", cfg.grid.kind))
    if cfg.savgol_window % 2 == 0 or cfg.savgol_window <= cfg.savgol_order:
        problems.append(
            ("savgol_window", f"an odd number > savgol_order ({cfg.savgol_order})", cfg.savgol_window)
        )
    for key in ("history_steps", "future_steps"):
        if getattr(cfg, key) < 1:
            problems.append((key, "an integer >= 1", getattr(cfg, key)))
    for key in ("rows", "cols"):
        if getattr(cfg.grid, key) < 1:
            problems.append((f"grid.{key}", "an integer >= 1", getattr(cfg.grid, key)))
    if cfg.sample_rate_hz <= 0:
        problems.append(("sample_rate_hz", "a positive rate (Hz)", cfg.sample_rate_hz))
    if cfg.split_by not in ("vehicle", "time"):
        problems.append(("split_by", "'vehicle' or 'time'", cfg.split_by))
    if len(cfg.split) != 3 or min(cfg.split) < 0 or sum(cfg.split) <= 0:
        problems.append(("split", "three non-negative fractions (train, val, test)", list(cfg.split)))
    if problems:
        key, expected, found = problems[0]
        others = [f"data.preprocess.{k} (expected {e}, found {f!r})" for k, e, f in problems[1:]]
        hint = "also wrong: " + "; ".join(others) if others else None
        raise ConfigValueError(f"data.preprocess.{key}", expected, found, hint=hint)
    return cfg
