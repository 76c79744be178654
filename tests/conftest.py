"""Shared fixtures: one preprocessing cache for the whole test session, wandb kept offline."""

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from torch.utils.data import DataLoader

from epn_lightning.data.dataset import collate_batch
from epn_lightning.models import TrajectoryModule
from tests.run_helpers import one_step_trainer

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")


@pytest.fixture(scope="session")
def shared_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache directory reused by every test that preprocesses the bundled data."""
    return tmp_path_factory.mktemp("epn-cache")


@pytest.fixture(autouse=True)
def _seed_and_one_thread() -> Iterator[None]:
    """Fixed seed; one intra-op thread (tiny tensors: more threads only oversubscribe the CPU)."""
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An EPN checkpoint after one training step on a synthetic batch (epn-predict, epn-export)."""
    from epn_lightning.testing import synthetic_batch

    torch.manual_seed(0)
    module = TrajectoryModule("epn")
    trainer = one_step_trainer()
    trainer.fit(
        module, DataLoader([synthetic_batch(8, 4, seed=0)], batch_size=None, collate_fn=collate_batch)
    )
    path = tmp_path_factory.mktemp("ckpt") / "epn.ckpt"
    trainer.save_checkpoint(path)
    return path
