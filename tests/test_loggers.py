"""The CSV writer keeps and extends a metrics.csv that an earlier run or another process wrote;
a fresh run starts its own."""

from pathlib import Path

import pytest

from epn_lightning.loggers import ContinuingExperimentWriter, CSVLogger
from tests.run_helpers import read_csv


def test_writer_keeps_an_existing_file_and_appends_under_its_columns(tmp_path: Path) -> None:
    metrics_file = tmp_path / "metrics.csv"
    metrics_file.write_text("epoch,step,val/ade_5s\n0,9,0.5\n")
    writer = ContinuingExperimentWriter(str(tmp_path))
    assert metrics_file.read_text() == "epoch,step,val/ade_5s\n0,9,0.5\n"  # not deleted on creation
    writer.log_metrics({"epoch": 1, "val/ade_5s": 0.4}, step=19)
    writer.save()
    header, rows = read_csv(metrics_file)
    assert header == ["epoch", "step", "val/ade_5s"]
    assert [(r["epoch"], r["step"], r["val/ade_5s"]) for r in rows] == [("0", "9", "0.5"), ("1", "19", "0.4")]


def test_writer_merges_columns_another_process_added(tmp_path: Path) -> None:
    """A writer created before another process extended the file (ddp_spawn fit, then test)."""
    writer = ContinuingExperimentWriter(str(tmp_path))
    metrics_file = tmp_path / "metrics.csv"
    metrics_file.write_text("epoch,step,train/loss\n0,4,0.25\n")
    writer.log_metrics({"test/rmse_5s": 3.0}, step=5)
    writer.save()
    header, rows = read_csv(metrics_file)
    assert header == ["epoch", "step", "test/rmse_5s", "train/loss"]
    assert rows[0] == {"epoch": "0", "step": "4", "test/rmse_5s": "", "train/loss": "0.25"}
    assert rows[1] == {"epoch": "", "step": "5", "test/rmse_5s": "3.0", "train/loss": ""}


def test_fresh_logger_removes_an_earlier_runs_file_and_a_resuming_one_keeps_it(tmp_path: Path) -> None:
    metrics_file = tmp_path / "csv" / "metrics.csv"
    metrics_file.parent.mkdir()
    metrics_file.write_text("epoch,step,val/ade_5s\n0,9,0.5\n")
    CSVLogger(save_dir=str(tmp_path), name="csv", version="", continue_existing=True)
    assert metrics_file.read_text() == "epoch,step,val/ade_5s\n0,9,0.5\n"
    with pytest.warns(UserWarning, match=r"metrics\.csv: removed the metrics of the earlier run"):
        CSVLogger(save_dir=str(tmp_path), name="csv", version="", continue_existing=False)
    assert not metrics_file.exists()
