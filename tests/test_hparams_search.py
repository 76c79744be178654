"""`hparams_search=optuna`: a real Optuna sweep whose objective is a validation metric, and the
refusals that keep a search off the test split."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tests.run_helpers import read_csv

TRIALS = 4
TINY = [
    "debug=fast",
    "logger=csv",
    "data.limit_samples=400",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "trainer.limit_test_batches=1",
]


def epn_train(tmp: Path, cache: Path, *overrides: str) -> subprocess.CompletedProcess:
    flags = [o for o in overrides if o.startswith("--")]
    command = [
        sys.executable,
        "-m",
        "epn_lightning.train",
        *flags,
        f"paths.cache_dir={cache}",
        f"paths.log_dir={tmp}",
        *(o for o in overrides if not o.startswith("--")),
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=900, cwd=tmp)


def best_validation_value(job: Path, name: str) -> float:
    """The lowest `name` over the validation epochs that the job's metrics.csv holds."""
    _, rows = read_csv(job / "csv" / "metrics.csv")
    values = [float(row[name]) for row in rows if row.get(name)]
    assert values, f"{job}: no {name} in metrics.csv"
    return min(values)


@pytest.fixture(scope="module")
def optuna_sweep(tmp_path_factory: pytest.TempPathFactory, shared_cache_dir: Path) -> Path:
    tmp = tmp_path_factory.mktemp("optuna")
    sweep_dir = tmp / "search"
    result = epn_train(
        tmp,
        shared_cache_dir,
        "hparams_search=optuna",
        f"hydra.sweeper.n_trials={TRIALS}",
        f"hydra.sweep.dir={sweep_dir}",
        *TINY,
    )
    assert result.returncode == 0, result.stderr[-6000:]
    return sweep_dir


@pytest.mark.slow
def test_the_objective_is_the_best_validation_value_of_each_trial(optuna_sweep: Path) -> None:
    results = yaml.safe_load((optuna_sweep / "optimization_results.yaml").read_text())
    jobs = sorted(p for p in optuna_sweep.iterdir() if (p / ".hydra").is_dir())
    assert len(jobs) == TRIALS
    validation = {job.name: best_validation_value(job, "val/ade_5s") for job in jobs}
    assert results["best_value"] == pytest.approx(min(validation.values()), rel=1e-6)
    tested = [float(read_csv(job / "csv" / "metrics.csv")[1][-1]["test/ade_5s"]) for job in jobs]
    assert all(abs(results["best_value"] - value) > 1e-9 for value in tested)  # not a test figure


@pytest.mark.slow
def test_each_trial_runs_the_sampled_settings(optuna_sweep: Path) -> None:
    results = yaml.safe_load((optuna_sweep / "optimization_results.yaml").read_text())
    assert set(results["best_params"]) == {"model.lr", "model.kl_weight", "model.sigma_t"}
    learning_rates = set()
    for job in (p for p in optuna_sweep.iterdir() if (p / ".hydra").is_dir()):
        config = yaml.safe_load((job / ".hydra" / "config.yaml").read_text())
        assert 1e-4 <= config["model"]["lr"] <= 1e-2
        assert 1e-3 <= config["model"]["kl_weight"] <= 1e-1
        assert 0.5 <= config["model"]["sigma_t"] <= 2.0
        learning_rates.add(config["model"]["lr"])
    assert len(learning_rates) == TRIALS


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (["optimized_metric=test/rmse_5s"], "config optimized_metric: expected a validation metric"),
        (["--multirun", "hydra/sweeper=optuna"], "config optimized_metric: expected the validation metric"),
    ],
    ids=["test_metric", "optuna_without_objective"],
)
def test_a_search_on_a_test_metric_is_refused_before_any_work(
    tmp_path: Path, shared_cache_dir: Path, overrides: list[str], expected: str
) -> None:
    result = epn_train(tmp_path, shared_cache_dir, *overrides, f"hydra.sweep.dir={tmp_path / 's'}", *TINY)
    assert result.returncode == 2, result.stderr[-3000:]
    assert expected in result.stderr
    assert not list(tmp_path.rglob("checkpoints")) and not (tmp_path / "s").exists()
