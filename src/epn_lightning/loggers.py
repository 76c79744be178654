"""Logger subclasses for behaviour Lightning's own loggers lack."""

import csv
import os
from typing import Any

from lightning.pytorch.loggers import CSVLogger as LightningCSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment
from lightning.pytorch.utilities import rank_zero_only, rank_zero_warn


class ContinuingExperimentWriter(ExperimentWriter):
    """ExperimentWriter that keeps an existing metrics.csv and appends under its columns.

    Lightning's writer deletes a metrics.csv it finds when it is created, so a run resumed with
    `ckpt_path=last` lost the rows of the epochs before the interruption, and it knows only the
    columns it logged itself, so it failed rewriting a header that another process (a `ddp_spawn`
    fit before the test pass) had extended. Here the file stays, and every save writes under the
    union of the file's columns and this writer's. Rows of an epoch that was interrupted part-way
    appear twice, once per attempt.
    """

    def _check_log_dir_exists(self) -> None:
        """Keep what is there (Lightning deletes metrics.csv here)."""

    def save(self) -> None:
        if self.metrics and self._fs.isfile(self.metrics_file_path):
            with self._fs.open(self.metrics_file_path, mode="r", newline="") as file:
                header = [key for key in next(csv.reader(file), []) if key]
            columns = sorted(set(self.metrics_keys) | set(header))
            if columns != header:
                self._rewrite_with_new_header(columns)
            self.metrics_keys = columns
        super().save()


class CSVLogger(LightningCSVLogger):
    """CSVLogger that continues a metrics.csv written by an earlier run or another process.

    A resumed run, or a test pass after a `ddp_spawn` fit (another process), appends to the same
    file, under the file's columns plus any new ones (`ContinuingExperimentWriter`).
    `continue_existing=False` (a fresh run) removes a metrics.csv left in its directory by an
    earlier run when the logger is created, with a warning, so the file holds this run's rows only.
    """

    def __init__(self, *args: Any, continue_existing: bool = True, **kwargs: Any):
        super().__init__(*args, **kwargs)
        if not continue_existing and rank_zero_only.rank == 0:
            metrics_file = os.path.join(self.log_dir, ExperimentWriter.NAME_METRICS_FILE)
            if self._fs.isfile(metrics_file):
                rank_zero_warn(
                    f"{metrics_file}: removed the metrics of the earlier run in this directory; "
                    "a fresh run starts its own (resume with ckpt_path=last to continue a run)"
                )
                self._fs.rm(metrics_file)

    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = ContinuingExperimentWriter(log_dir=self.log_dir)
        return self._experiment
