"""Logger subclasses for behaviour Lightning's own loggers lack."""

import csv

from lightning.pytorch.loggers import CSVLogger as LightningCSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment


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
    """

    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = ContinuingExperimentWriter(log_dir=self.log_dir)
        return self._experiment
