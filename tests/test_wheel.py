"""The wheel `python -m build` makes is a working install on its own: it carries the Hydra configs
(conf/**/*.yaml) and the bundled sample data, and, installed in a fresh venv that cannot see the
source tree, `epn-train debug=fast` runs from an empty directory and `epn-eval --help` composes.

The fresh venv gets the wheel alone (`pip install --no-deps --no-index`); the pinned dependencies
come from this project's .venv through a .pth file that appends its site-packages to sys.path
(a plain path line: the .venv's own .pth files, the editable install's among them, are not run)."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PACKAGE_SRC = REPO / "src" / "epn_lightning"
BUILD_LEFTOVERS = [REPO / "build", REPO / "dist", REPO / "src" / "epn_lightning.egg-info"]


def _source_files(subdir: str, pattern: str) -> set[str]:
    """Files of the source package under `subdir`, as wheel paths (epn_lightning/...)."""
    root = PACKAGE_SRC / subdir
    return {
        "epn_lightning/" + p.relative_to(PACKAGE_SRC).as_posix()
        for p in root.glob(pattern)
        if p.is_file() and "__pycache__" not in p.parts
    }


def _fresh_env(venv: Path) -> dict[str, str]:
    """The environment of a user of the installed wheel: the venv's bin first on PATH, no
    PYTHONPATH (nor other PYTHON* settings), no EPN_* (EPN_ROOT would move the outputs),
    wandb offline."""
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("PYTHON", "EPN_")) and k not in {"VIRTUAL_ENV", "PYTEST_CURRENT_TEST"}
    }
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONNOUSERSITE"] = "1"
    env["WANDB_MODE"] = "offline"
    env["WANDB_SILENT"] = "true"
    return env


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`python -m build --wheel --no-isolation` from the repository root, into a temporary
    directory; removes the build/ (and egg-info) that setuptools writes in the checkout, when it
    was not there before."""
    existed = {path: path.exists() for path in BUILD_LEFTOVERS}
    outdir = tmp_path_factory.mktemp("wheel")
    try:
        result = subprocess.run(
            [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(outdir)],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        for path, was_there in existed.items():
            if not was_there:
                shutil.rmtree(path, ignore_errors=True)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    wheels = list(outdir.glob("epn_lightning-*.whl"))
    assert len(wheels) == 1, sorted(p.name for p in outdir.iterdir())
    return wheels[0]


@pytest.fixture(scope="module")
def venv(wheel: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the wheel installed and the .venv's dependencies importable."""
    venv = tmp_path_factory.mktemp("fresh") / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet"]
        + ["--no-deps", "--no-index", "--no-cache-dir", str(wheel)],
        check=True,
        timeout=300,
        env=_fresh_env(venv),
    )
    site_packages = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True,
        capture_output=True,
        text=True,
        env=_fresh_env(venv),
    ).stdout.strip()
    deps = sysconfig.get_path("purelib")  # this interpreter's (the project .venv's) site-packages
    (Path(site_packages) / "zz_epn_dependencies.pth").write_text(deps + "\n")
    return venv


def test_wheel_carries_configs_and_sample_data(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for expected in [
        "epn_lightning/conf/train.yaml",
        "epn_lightning/conf/eval.yaml",
        "epn_lightning/conf/model/epn.yaml",
        "epn_lightning/conf/hydra/default.yaml",
        "epn_lightning/conf/hydra/launcher/slurm.yaml",
        "epn_lightning/conf/debug/fast.yaml",
        "epn_lightning/conf_path.py",
        "epn_lightning/sample_data/highd/01_tracks.csv.gz",
    ]:
        assert expected in names, expected
    configs = _source_files("conf", "**/*.yaml")
    assert len(configs) > 30, configs
    assert configs - names == set(), "configs missing from the wheel"
    sample_data = _source_files("sample_data", "**/*")
    assert len(sample_data) > 10, sample_data
    assert sample_data - names == set(), "sample data missing from the wheel"
    # Nothing but the source tree's files (a stale build/lib would add others).
    packaged = {n for n in names if n.startswith("epn_lightning/")}
    stale = {n for n in packaged if not (PACKAGE_SRC.parent / n).is_file()}
    assert stale == set(), stale
    entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    scripts = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "epn-train = epn_lightning.train:main" in scripts
    assert "epn-eval = epn_lightning.evaluate:main" in scripts


def test_fresh_venv_imports_the_wheel_not_the_checkout(venv: Path, tmp_path: Path) -> None:
    code = textwrap.dedent(
        """
        import json, sys
        import epn_lightning, epn_lightning.conf_path as conf_path, lightning
        print(json.dumps({"package": epn_lightning.__file__, "conf": conf_path.CONFIG_DIR,
                          "lightning": lightning.__file__, "path": sys.path}))
        """
    )
    result = subprocess.run(
        [str(venv / "bin" / "python"), "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=_fresh_env(venv),
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    seen = json.loads(result.stdout.strip().splitlines()[-1])
    assert Path(seen["package"]).is_relative_to(venv), seen["package"]
    assert Path(seen["conf"]).is_relative_to(venv), seen["conf"]
    assert (Path(seen["conf"]) / "train.yaml").is_file()
    assert not any(Path(p).is_relative_to(REPO / "src") for p in seen["path"] if p), seen["path"]


def _run_installed(venv: Path, script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """The venv's console script `script` with `args`, in `cwd`, with the fresh venv's environment."""
    return subprocess.run(
        [str(venv / "bin" / script), *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=_fresh_env(venv),
        timeout=600,
    )


def test_wheel_trains_from_an_empty_directory(venv: Path, tmp_path: Path) -> None:
    workdir = tmp_path / "empty"
    workdir.mkdir()
    result = _run_installed(venv, "epn-train", "debug=fast", cwd=workdir)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    # debug=fast: outputs/debug/train/<data>/<variant>/<run id> (conf/hydra/default.yaml)
    run_dirs = list((workdir / "outputs" / "debug" / "train" / "highd" / "epn").iterdir())
    assert len(run_dirs) == 1, run_dirs
    run_dir = run_dirs[0]
    assert (run_dir / "checkpoints" / "last.ckpt").stat().st_size > 0
    assert list((run_dir / "checkpoints").glob("best-epoch*.ckpt"))
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["model"] == "epn" and metrics["dataset"] == "highd"
    assert metrics["samples"] > 0
    assert set(metrics["rmse"]) == {"1s", "2s", "3s", "4s", "5s"}
    assert all(value > 0 for value in metrics["rmse"].values())
    # It read the sample data the wheel installed, not the checkout's copy.
    data_root = Path(metrics["trained_on"]["root"])
    assert data_root.is_relative_to(venv) and data_root.name == "highd", data_root
    # Hydra composed the installed conf/.
    assert str(venv) in (run_dir / ".hydra" / "hydra.yaml").read_text()
    # Only outputs/ and the preprocessing cache (.cache/epn) in the starting directory.
    assert {p.name for p in workdir.iterdir()} <= {"outputs", ".cache"}, list(workdir.iterdir())


def test_wheel_eval_help(venv: Path, tmp_path: Path) -> None:
    result = _run_installed(venv, "epn-eval", "--help", cwd=tmp_path)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    assert "task_name: eval" in result.stdout
    assert "ckpt_path: ???" in result.stdout
    assert "epn_r" in result.stdout  # the model group's options, listed from the installed conf/model/
    assert list(tmp_path.iterdir()) == []
