"""A real `epn-train --multirun experiment=ablation` sweep with tiny limits, and its tables."""

import subprocess
import sys
from pathlib import Path

import pytest

from epn_lightning.models.variants import VARIANTS
from epn_lightning.report.metrics_json import read_metrics_json
from epn_lightning.runs import RUNNING_FILE
from tests.run_helpers import png_size

TINY = [
    "debug=fast",
    "data.limit_samples=400",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "trainer.limit_test_batches=2",
]


def run_sweep(
    sweep_dir: Path, cache: Path, *overrides: str, models: str | None = None
) -> subprocess.CompletedProcess:
    """All ablation variants (experiment=ablation), or the comma-separated `models` only."""
    command = [
        sys.executable,
        "-m",
        "epn_lightning.train",
        "--multirun",
        "experiment=ablation" if models is None else f"model={models}",
        f"hydra.sweep.dir={sweep_dir}",
        f"paths.cache_dir={cache}",
        f"paths.log_dir={sweep_dir.parent}",
        *TINY,
        *overrides,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=900)


def table_rows(markdown: str) -> dict[str, list[str]]:
    """First cell (variant label) -> the other cells, for the data rows of a Markdown table."""
    rows = {}
    for line in markdown.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if (
            line.startswith("|")
            and cells[0] not in ("", "Methods", "Method")
            and not set(cells[0]) <= {"-", ":"}
        ):
            rows[cells[0]] = cells[1:]
    return rows


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory, shared_cache_dir: Path) -> Path:
    sweep_dir = tmp_path_factory.mktemp("sweep") / "ablation"
    result = run_sweep(sweep_dir, shared_cache_dir, "logger=default")
    assert result.returncode == 0, result.stderr[-6000:]
    return sweep_dir


@pytest.mark.slow
def test_sweep_runs_every_variant_with_its_own_wandb_run(sweep: Path) -> None:
    jobs = sorted(
        (p for p in sweep.iterdir() if (p / ".hydra").is_dir()), key=lambda p: int(p.name.split("_")[0])
    )
    # the sweep globs conf/model/ (alphabetical job order); every variant file is one job
    assert sorted(job.name.split("_", 1)[1] for job in jobs) == sorted(VARIANTS)
    run_ids = set()
    for job in jobs:
        offline = list((job / "wandb").glob("offline-run-*"))
        assert len(offline) == 1, job
        run_ids.add(offline[0].name.rsplit("-", 1)[1])
    assert len(run_ids) == len(jobs)


@pytest.mark.slow
def test_table4_matches_every_job(sweep: Path) -> None:
    rows = table_rows((sweep / "table4.md").read_text())
    for job in (p for p in sweep.iterdir() if (p / "metrics.json").is_file()):
        metrics = read_metrics_json(job / "metrics.json")
        cells = rows[VARIANTS[metrics["model"]].label]
        for index, horizon in enumerate(("1s", "2s", "3s", "4s", "5s")):
            expected = "/".join(f"{metrics[q][horizon]:.2f}" for q in ("rmse", "ade", "fde"))
            assert cells[index].replace("**", "") == expected, (metrics["model"], horizon)
        assert metrics["protocol"] in cells[5]
    assert len(rows) == len(VARIANTS)
    assert "RMSE" in (sweep / "table1.md").read_text()
    assert png_size(sweep / "rmse_over_horizon.png")[0] > 0


FAILING_SWEEPS = {
    # a zero-width decoder LSTM: EPN's job crashes when it builds it; the rule has no decoder
    "crash": (["model.net.decoder_hidden=0"], "constant_velocity,epn", "EPN", "Constant velocity"),
    # a refused value (a ConfigValueError) in one job of a joblib sweep: the error crosses the
    # worker's process boundary pickled, so the parent records it and the other job runs
    "refused_joblib": (
        ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "model.sigma_t=-1.0,1.0"],
        "constant_velocity",
        "Constant velocity (model.sigma_t=-1.0)",
        "Constant velocity (model.sigma_t=1.0)",
    ),
    # the same under submitit's local executor, which pickles each job's result (and error) too
    "refused_submitit": (
        ["hydra/launcher=submitit_local", "model.sigma_t=-1.0,1.0"],
        "constant_velocity",
        "Constant velocity (model.sigma_t=-1.0)",
        "Constant velocity (model.sigma_t=1.0)",
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(FAILING_SWEEPS))
def test_failed_job_is_a_failed_row(tmp_path: Path, shared_cache_dir: Path, case: str) -> None:
    """A job that crashes or is refused shows as FAILED in table4.md, the other job runs and has
    its row, no running.json stays behind; the sweep still exits non-zero."""
    overrides, models, failed, ok = FAILING_SWEEPS[case]
    sweep_dir = tmp_path / "broken"
    result = run_sweep(sweep_dir, shared_cache_dir, "logger=csv", *overrides, models=models)
    assert result.returncode != 0
    rows = table_rows((sweep_dir / "table4.md").read_text())
    assert set(rows) == {failed, ok}
    assert "FAILED" in " ".join(rows[failed])
    assert "FAILED" not in " ".join(rows[ok])
    assert not list(sweep_dir.glob(f"*/{RUNNING_FILE}"))
    if case.startswith("refused"):
        assert "config model.sigma_t" in " ".join(rows[failed])
        assert "TypeError" not in result.stderr  # the refused job's error was unpickled in the parent
    if case == "refused_joblib":  # submitit writes a job's own stderr to its log folder
        assert "epn-train: error: config model.sigma_t: expected a latent std >= 0" in result.stderr


@pytest.mark.slow
def test_ddp_sim_inside_a_sweep(tmp_path: Path, shared_cache_dir: Path) -> None:
    sweep_dir = tmp_path / "ddp"
    result = run_sweep(
        sweep_dir, shared_cache_dir, "logger=csv", "trainer=ddp_sim", models="constant_velocity,pcs_lstm"
    )
    assert result.returncode == 0, result.stderr[-6000:]
    rows = table_rows((sweep_dir / "table4.md").read_text())
    assert {"Constant velocity", "PCS-LSTM"} <= set(rows)


@pytest.mark.slow
def test_seeds_sweep_summarises_mean_and_spread(tmp_path: Path, shared_cache_dir: Path) -> None:
    """model × seed: table4 has one row per job, seeds.md one per variant. Constant velocity does
    not depend on the seed (spread exactly 0); EPN's two runs are listed by seed."""
    sweep_dir = tmp_path / "seeds"
    result = run_sweep(sweep_dir, shared_cache_dir, "logger=csv", "seed=1,2", models="constant_velocity,epn")
    assert result.returncode == 0, result.stderr[-6000:]
    assert not list(sweep_dir.glob(f"*/{RUNNING_FILE}"))  # removed by the callback at each job's end
    assert set(table_rows((sweep_dir / "table4.md").read_text())) == {
        "Constant velocity [seed 1]",
        "Constant velocity [seed 2]",
        "EPN [seed 1]",
        "EPN [seed 2]",
    }
    rows = table_rows((sweep_dir / "seeds.md").read_text())
    assert list(rows) == ["EPN", "Constant velocity"]
    assert rows["EPN"][0] == rows["Constant velocity"][0] == "2"
    assert all(cell.replace("**", "").endswith("± 0.00") for cell in rows["Constant velocity"][1:8])
    first, second = (read_metrics_json(sweep_dir / f"{n}_epn" / "metrics.json") for n in (2, 3))
    assert rows["EPN"][8].replace("**", "") == (
        f"{first['rmse']['5s']:.2f} (seed 1), {second['rmse']['5s']:.2f} (seed 2)"
    )


@pytest.mark.slow
def test_swept_setting_labels_the_rows(tmp_path: Path, shared_cache_dir: Path) -> None:
    """A real `model.sigma_t=1.0,1.3` multirun: Hydra's overrides.yaml gives each row its setting;
    the shared overrides (logger, data limits) and hydra.* do not appear in the labels."""
    sweep_dir = tmp_path / "setting"
    result = run_sweep(
        sweep_dir, shared_cache_dir, "logger=csv", "model.sigma_t=1.0,1.3", models="constant_velocity"
    )
    assert result.returncode == 0, result.stderr[-6000:]
    assert list(table_rows((sweep_dir / "table4.md").read_text())) == [
        "Constant velocity (model.sigma_t=1.0)",
        "Constant velocity (model.sigma_t=1.3)",
    ]
    assert not (sweep_dir / "seeds.md").exists()  # one run per setting


def test_default_sweep_directory_from_a_fresh_directory(tmp_path: Path, shared_cache_dir: Path) -> None:
    """`epn-train --multirun` as a user starts it: no hydra.sweep.dir, no EPN_ROOT. Hydra resolves
    the sweep directory before it sets its config, so paths.root_dir must not need that config; the
    sweep (debug=fast) lands under ./outputs/debug/train/multirun/<data>/<date_time>/ of the
    directory it starts from, apart from real sweeps."""
    import os

    env = {k: v for k, v in os.environ.items() if k != "EPN_ROOT"}
    command = [
        sys.executable,
        "-m",
        "epn_lightning.train",
        "--multirun",
        "model=constant_velocity,lane_keeping",
    ]
    command += [f"paths.cache_dir={shared_cache_dir}", "logger=csv", *TINY]
    result = subprocess.run(command, capture_output=True, text=True, timeout=900, cwd=tmp_path, env=env)
    assert result.returncode == 0, result.stderr[-6000:]
    assert not (tmp_path / "outputs" / "train").exists()
    (sweep_dir,) = (tmp_path / "outputs" / "debug" / "train" / "multirun" / "highd").iterdir()
    assert sorted(p.name for p in sweep_dir.iterdir() if p.is_dir()) == [
        "0_constant_velocity",
        "1_lane_keeping",
    ]
    assert set(table_rows((sweep_dir / "table4.md").read_text())) == {"Constant velocity", "Lane keeping"}
