"""Logger subclasses for behaviour Lightning's own loggers lack."""

import csv
from typing import Any

from lightning.pytorch.loggers import CSVLogger as LightningCSVLogger


class CSVLogger(LightningCSVLogger):
    """CSVLogger that continues a metrics.csv written by another process.

    A resumed run, or a test pass after a `ddp_spawn` fit (another process), appends to the same
    file; Lightning's writer knows only the columns it logged itself and fails when it rewrites
    the header. Here the writer starts from the existing file's columns.
    """

    @property
    def experiment(self) -> Any:
        writer = super().experiment
        if not writer.metrics_keys and writer._fs.isfile(writer.metrics_file_path):
            with writer._fs.open(writer.metrics_file_path, mode="r", newline="") as file:
                header = next(csv.reader(file), [])
            writer.metrics_keys = sorted(key for key in header if key)
        return writer
