"""Where the Hydra configs are: the repository's conf/ (the package is installed editable)."""

from pathlib import Path

CONFIG_DIR = str(Path(__file__).resolve().parents[2] / "conf")
"""Absolute path of the repository's conf/."""
