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


HYDRAS_OWN_HELP = """
import sys
import importlib
sys.argv = ["{prog}", "--help", *{overrides!r}]
importlib.import_module("{module}").main.__wrapped__()  # hydra.main's app, without fast_help
"""


@pytest.mark.parametrize("prog", sorted(HYDRA_APPS))
def test_fast_help_prints_hydras_own_help(prog: str) -> None:
    """fast_help's `--help` (the config groups listed from one repository) is, to the character,
    what Hydra prints by itself, with and without an override."""
    for overrides in ([], ["+probe=3"]):
        ours = subprocess.run(
            [sys.executable, "-m", HYDRA_APPS[prog], "--help", *overrides],
            capture_output=True,
            text=True,
            timeout=120,
        )
        code = HYDRAS_OWN_HELP.format(prog=prog, module=HYDRA_APPS[prog], overrides=overrides)
        hydras = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert ours.returncode == hydras.returncode == 0, ours.stderr[-2000:] + hydras.stderr[-2000:]
        assert "== Configuration groups ==" in ours.stdout and "model: _base" in ours.stdout
        assert ours.stdout == hydras.stdout


def test_fast_help_leaves_hydra_as_it_was() -> None:
    """After a `--help` the loader builds its repositories as before (the shim is undone)."""
    from hydra._internal.config_loader_impl import ConfigLoaderImpl

    from epn_lightning.hydra_app import shared_group_listing

    build = ConfigLoaderImpl._parse_overrides_and_create_caching_repo
    with shared_group_listing():
        assert ConfigLoaderImpl._parse_overrides_and_create_caching_repo is not build
    assert ConfigLoaderImpl._parse_overrides_and_create_caching_repo is build
