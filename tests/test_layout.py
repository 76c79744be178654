"""The package layout: entry points and the libraries behind them, and which layer imports which."""

import ast
import importlib
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "epn_lightning"
MAIN_GUARD = 'if __name__ == "__main__":'


def imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def imports_of(package: str, prefix: str) -> set[str]:
    """`<file>: <module>` for every import of `prefix` (a package) in src/epn_lightning/<package>/."""
    return {
        f"{path.relative_to(SRC)}: {name}"
        for path in (SRC / package).rglob("*.py")
        for name in imported_modules(path)
        if name == prefix or name.startswith(prefix + ".")
    }


@pytest.mark.parametrize("package", ["data", "models", "metrics", "sim"])
def test_lower_layers_do_not_import_report(package: str) -> None:
    """data/, models/, metrics/ and sim/ write through epn_lightning.atomic, not report/."""
    assert not imports_of(package, "epn_lightning.report")


def test_the_simulator_is_off_the_data_path() -> None:
    """Only the `python -m epn_lightning.data.simulate` shim in data/ reaches sim/."""
    assert imports_of("data", "epn_lightning.sim") == {"data/simulate.py: epn_lightning.sim.simulate"}


def test_entry_points_take_the_run_protocol_from_runs_not_from_a_cli_module() -> None:
    for name in ("train.py", "evaluate.py"):
        assert "epn_lightning.report.cli" not in imported_modules(SRC / name), name


def test_console_scripts_and_python_m_entry_points() -> None:
    """Every console script names a callable; the modules users call with `python -m` run main."""
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    for name, target in scripts.items():
        module, function = target.split(":")
        assert callable(getattr(importlib.import_module(module), function)), name
    for module in ("train", "evaluate", "prepare", "bench", "export", "predict_cli", "sim/simulate"):
        text = (SRC / f"{module}.py").read_text(encoding="utf-8")
        assert MAIN_GUARD in text.split("\n\n\n")[-1] and "main()" in text.split(MAIN_GUARD)[-1], module
