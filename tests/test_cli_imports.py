"""Every console script answers `--help` without importing torch, Lightning or wandb, and the
stored schema fields that let Hydra compose without them match the signatures they come from."""

import subprocess
import sys

import pytest

from epn_lightning._schema_fields import SCHEMA_FIELDS
from epn_lightning.schemas import signature_fields
from tests.run_helpers import heavy_imports, imported_modules

HYDRA_APPS = {
    "epn-prepare": "epn_lightning.prepare",
    "epn-train": "epn_lightning.train",
    "epn-eval": "epn_lightning.evaluate",
    "epn-predict": "epn_lightning.predict_cli",
    "epn-export": "epn_lightning.export_cli",
}
ARGPARSE_APPS = {"epn-bench": "epn_lightning.bench"}


def help_of(module: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-X", "importtime", "-m", module, "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize("prog", sorted(HYDRA_APPS))
def test_hydra_app_help_imports_no_torch(prog: str) -> None:
    result = help_of(HYDRA_APPS[prog])
    assert result.returncode == 0, result.stderr[-2000:]
    assert "== Configuration groups ==" in result.stdout  # Hydra composed the config
    assert "epn_lightning.schemas" in imported_modules(result.stderr)
    assert heavy_imports(result.stderr) == set()


@pytest.mark.parametrize("prog", sorted(ARGPARSE_APPS))
def test_argparse_app_help_imports_no_torch(prog: str) -> None:
    result = help_of(ARGPARSE_APPS[prog])
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"usage: {prog}" in result.stdout
    assert heavy_imports(result.stderr) == set()


def test_stored_schema_fields_match_the_signatures() -> None:
    """`python -m epn_lightning.schemas` regenerates _schema_fields.py when a signature changes."""
    assert signature_fields() == SCHEMA_FIELDS
