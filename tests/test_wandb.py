"""wandb: a resumed run continues its wandb run, log_model records the best and last checkpoints
as artifacts, the console stays free of wandb's noise, and docs/wandb_sweep.yaml names real keys."""

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import pytest
import yaml
from omegaconf import OmegaConf

from epn_lightning.callbacks import RunCheckpoint
from epn_lightning.loggers import WANDB_RUN_ID_FILE, WandbLogger, stored_wandb_run_id, wandb_run_id
from epn_lightning.models import TrajectoryModule
from epn_lightning.schemas import validate_config
from epn_lightning.search import check_objective
from tests.run_helpers import run_train
from tests.test_schemas import composed

SWEEP_FILE = Path(__file__).resolve().parents[1] / "docs" / "wandb_sweep.yaml"

TINY = [
    "debug=fast",
    "data.limit_samples=400",
    "trainer.limit_train_batches=2",
    "trainer.limit_val_batches=1",
    "model=epn_r",
    "logger=default",
    "logger.wandb.log_model=true",
    "test_after_fit=false",
]


def wandb_records(offline_run: Path) -> list[dict]:
    """The records of an offline run's .wandb file, read by wandb's own reader
    (`wandb leet inspect --json`: one JSON object per record, with its `type`)."""
    command = [sys.executable, "-m", "wandb", "leet", "inspect", "--json", str(offline_run)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=True)
    records = [json.loads(line) for line in result.stdout.splitlines() if line.strip()]
    assert records and records[0]["type"] == "header", result.stderr
    return records


def of_type(records: list[dict], kind: str) -> list[dict]:
    return [record[kind] for record in records if record["type"] == kind]


@dataclass
class Attempts:
    """A run directory trained in two attempts: each one's console output and offline run records."""

    run_dir: Path
    outputs: list[str]
    records: list[list[dict]]


@pytest.fixture(scope="module")
def resumed(tmp_path_factory: pytest.TempPathFactory, shared_cache_dir: Path) -> Attempts:
    """One epoch with log_model=true, then a resume to two epochs (ckpt_path=last), both with
    wandb's console output on (no WANDB_SILENT)."""
    tmp = tmp_path_factory.mktemp("wandb")
    run_dir = tmp / "run"
    outputs = []
    with pytest.MonkeyPatch.context() as patch:
        patch.delenv("WANDB_SILENT", raising=False)
        patch.setenv("WANDB_DATA_DIR", str(tmp / "wandb-data"))  # artifact staging
        patch.setenv("WANDB_CACHE_DIR", str(tmp / "wandb-cache"))
        for attempt in (["trainer.max_epochs=1"], ["trainer.max_epochs=2", "ckpt_path=last"]):
            result = run_train(run_dir, shared_cache_dir, *TINY, *attempt)
            outputs.append(result.stdout + result.stderr)
    offline_runs = sorted((run_dir / "wandb").glob("offline-run-*"))  # by start time
    assert len(offline_runs) == 2
    return Attempts(run_dir, outputs, [wandb_records(p) for p in offline_runs])


@pytest.mark.slow
def test_a_resumed_run_continues_its_wandb_run(resumed: Attempts) -> None:
    """Both attempts wrote offline-run-<date>-<id> under the id stored in the run directory."""
    stored = (resumed.run_dir / WANDB_RUN_ID_FILE).read_text().strip()
    names = sorted(p.name for p in (resumed.run_dir / "wandb").glob("offline-run-*"))
    assert [name.rsplit("-", 1)[1] for name in names] == [stored, stored]
    assert [[run["run_id"] for run in of_type(r, "run")] for r in resumed.records] == [[stored], [stored]]
    epochs = [
        {row["item"]["epoch"] for row in of_type(r, "history") if "epoch" in row["item"]}
        for r in resumed.records
    ]
    assert epochs == [{0}, {1}]  # each attempt logs its own epochs


@pytest.mark.slow
def test_log_model_records_the_best_and_the_last_checkpoint(resumed: Attempts) -> None:
    """Each attempt's offline run holds model-<run id> artifacts: the best checkpoint under
    `best`, last.ckpt under `last` (the resumed attempt logs the best it restored or saved)."""
    stored = (resumed.run_dir / WANDB_RUN_ID_FILE).read_text().strip()
    for records in resumed.records:
        by_alias = {}
        for artifact in of_type(records, "artifact"):
            assert (artifact["name"], artifact["type"]) == (f"model-{stored}", "model")
            (entry,) = artifact["manifest"]["contents"]
            assert entry["path"] == "model.ckpt"
            assert Path(entry["local_path"]).stat().st_size == int(entry["size"]) > 0  # the staged copy
            for alias in artifact["aliases"]:
                by_alias[alias] = json.loads(artifact["metadata"])["original_filename"]
        assert by_alias["best"].startswith("best-epoch") and by_alias["last"] == "last.ckpt"
        assert by_alias["latest"] == "last.ckpt"  # the newest version is the last checkpoint


def test_the_logger_keeps_every_checkpoint_callback_of_the_trainer(tmp_path: Path) -> None:
    """Lightning calls log_graph when a fit starts: it registers all the trainer's checkpoint
    callbacks, so a resumed fit that saves no new best still logs the best one it restored."""
    best = RunCheckpoint(dirpath=tmp_path, monitor="val/ade_5s", save_top_k=1)
    last = RunCheckpoint(dirpath=tmp_path, filename="last", monitor=None, save_top_k=1)
    trainer = L.Trainer(logger=False, callbacks=[best, last], accelerator="cpu", enable_progress_bar=False)
    module = TrajectoryModule("epn")
    module.trainer = trainer
    logger = WandbLogger(save_dir=str(tmp_path), offline=True, log_model=True)
    logger.log_graph(module)
    assert list(logger._checkpoint_callbacks.values()) == [best, last]
    unlogged = WandbLogger(save_dir=str(tmp_path), offline=True, log_model=False)
    unlogged.log_graph(module)
    assert not unlogged._checkpoint_callbacks


@pytest.mark.slow
def test_console_has_no_wandb_noise(resumed: Attempts) -> None:
    """No warning about the `anonymous` setting and no end-of-run summary table; wandb still says
    where the run is and how to sync it."""
    for output in resumed.outputs:
        assert "anonymous" not in output
        assert "Run summary" not in output
        assert "wandb sync" in output and "offline" in output


def test_the_run_id_is_new_for_a_fresh_run_and_stored_for_a_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("WANDB_RUN_ID", raising=False)
    first = wandb_run_id(tmp_path, tmp_path, resuming=False)
    assert (tmp_path / WANDB_RUN_ID_FILE).read_text() == first + "\n"
    assert wandb_run_id(tmp_path, tmp_path, resuming=True) == first
    fresh = wandb_run_id(tmp_path, tmp_path, resuming=False)  # overwrite_run_dir: a new wandb run
    assert fresh != first and wandb_run_id(tmp_path, tmp_path, resuming=True) == fresh
    assert wandb_run_id(tmp_path, tmp_path, resuming=True, requested="chosen1") == "chosen1"
    monkeypatch.setenv("WANDB_RUN_ID", "agent123")  # `wandb agent` names the run it started
    assert wandb_run_id(tmp_path, tmp_path, resuming=False) == "agent123"


def test_a_run_without_the_id_file_resumes_the_newest_wandb_run(tmp_path: Path) -> None:
    assert stored_wandb_run_id(tmp_path, tmp_path) is None
    for name in ("offline-run-20250101_120000-old0001", "run-20250102_080000-new0002", "latest-run"):
        (tmp_path / "wandb" / name).mkdir(parents=True)
    assert stored_wandb_run_id(tmp_path, tmp_path) == "new0002"


def test_the_logger_passes_no_anonymous_setting_and_allows_offline_artifacts(tmp_path: Path) -> None:
    logger = WandbLogger(save_dir=str(tmp_path), offline=True, log_model=True, settings={"quiet": True})
    assert "anonymous" not in logger._wandb_init
    assert logger._wandb_init["settings"] == {"quiet": True}
    assert logger._offline


def test_the_sweep_names_real_keys_and_selects_by_the_validation_metric() -> None:
    """docs/wandb_sweep.yaml: every parameter composes as an epn-train override to a key that
    exists and passes the schema; the metric is the validation metric the best checkpoint uses."""
    sweep = yaml.safe_load(SWEEP_FILE.read_text())
    assert sweep["program"] == "epn-train" and sweep["method"] == "bayes"
    assert sweep["command"] == ["${env}", "${program}", "${args_no_hyphens}"]
    values = {
        key: [spec["value"]] if "value" in spec else spec.get("values") or [spec["min"], spec["max"]]
        for key, spec in sweep["parameters"].items()
    }
    for end in (0, -1):  # each parameter at its lowest, then at its highest value
        overrides = {key: str(options[end]) for key, options in values.items()}
        cfg = composed(*(f"{key}={value}" for key, value in overrides.items()))
        for key, value in overrides.items():
            assert str(OmegaConf.select(cfg, key, throw_on_missing=True)).lower() == value.lower(), key
        validate_config(cfg)
    metric = sweep["metric"]
    check_objective(metric["name"], "")
    assert metric == {"name": composed().callbacks.model_checkpoint.monitor, "goal": "minimize"}


def test_the_sweep_file_is_what_docs_wandb_md_shows() -> None:
    doc = (SWEEP_FILE.parent / "wandb.md").read_text()
    assert SWEEP_FILE.read_text().strip() in doc
    assert os.path.basename(SWEEP_FILE) in doc
