"""Shared fixtures: one preprocessing cache for the whole test session, wandb kept offline."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")


@pytest.fixture(scope="session")
def shared_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache directory reused by every test that preprocesses the bundled data."""
    return tmp_path_factory.mktemp("epn-cache")
