"""Where the Hydra configs are: the package's conf/ (src/epn_lightning/conf/), shipped in the wheel."""

import copy
import functools
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

CONFIG_DIR = str(Path(__file__).resolve().parent / "conf")
"""Absolute path of the package's conf/ (an installed wheel carries it as package data)."""


def group_options(group: str) -> list[str]:
    """The options of a config group (`data` -> highd, ngsim, ...): conf/<group>/*.yaml, sorted,
    without the `_`-prefixed shared files."""
    return sorted(p.stem for p in (Path(CONFIG_DIR) / group).glob("*.yaml") if not p.stem.startswith("_"))


@functools.cache
def _read_yaml(relative: str) -> Any:
    """A conf/ file as plain containers, read once per process."""
    return OmegaConf.to_container(OmegaConf.load(Path(CONFIG_DIR) / relative), resolve=False)


def yaml_defaults(relative: str, *keys: str) -> dict[str, Any]:
    """The values a conf/ YAML file sets (`relative`, e.g. "model/_base.yaml"), at `keys` inside
    it, unresolved: the Python defaults of the classes those values configure read them from
    here, so each default is written once, in the YAML."""
    node: Any = copy.deepcopy(_read_yaml(relative))
    for key in keys:
        node = node[key]
    assert isinstance(node, dict)
    return node
