"""Safe checkpoint loading with clear errors for checkpoints of another model or dataset."""

from pathlib import Path
from typing import Any

import torch

from epn_lightning.models.module import SHAPE_HPARAMS, TrajectoryModule


class CheckpointMismatchError(ValueError):
    """A checkpoint that does not fit the requested model or data configuration."""


def read_hyperparameters(path: Path) -> dict[str, Any]:
    """The hyperparameters stored in a checkpoint, loaded with `weights_only=True`."""
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise CheckpointMismatchError(f"{path}: not a loadable epn-lightning checkpoint ({error})") from error
    hparams = checkpoint.get("hyper_parameters") if isinstance(checkpoint, dict) else None
    if not isinstance(hparams, dict) or "variant" not in hparams:
        raise CheckpointMismatchError(
            f"{path}: no epn-lightning hyperparameters (variant, data shape) in this checkpoint"
        )
    return hparams


def check_compatible(
    path: Path, hparams: dict[str, Any], data_shape: dict[str, Any], variant: str | None
) -> None:
    """Raise CheckpointMismatchError naming every setting that differs."""
    problems = [
        f"{key}: checkpoint {hparams.get(key)!r}, data config {data_shape[key]!r}"
        for key in SHAPE_HPARAMS
        if key in data_shape and hparams.get(key) != data_shape[key]
    ]
    if variant is not None and hparams["variant"] != variant:
        problems.insert(0, f"variant: checkpoint {hparams['variant']!r}, requested {variant!r}")
    if problems:
        raise CheckpointMismatchError(
            f"{path} does not match the requested configuration: " + "; ".join(problems)
        )


def load_module(path: Path, data_shape: dict[str, Any], variant: str | None = None) -> TrajectoryModule:
    """Load a TrajectoryModule after checking it fits `data_shape` (and `variant` if given)."""
    hparams = read_hyperparameters(path)
    check_compatible(path, hparams, data_shape, variant)
    return TrajectoryModule.load_from_checkpoint(path, map_location="cpu", weights_only=True)
