"""Hydra callback that keeps a sweep's tables current: after every job and at the end."""

import logging
import traceback
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from epn_lightning.report.cli import aggregate_sweep
from epn_lightning.runs import (
    has_error,
    in_multirun,
    remove_running_marker,
    write_error,
    write_running_marker,
)

log = logging.getLogger(__name__)


class SweepReportCallback(Callback):
    """Marks running jobs, records failed ones in their directory and re-aggregates the sweep
    after each job, so the tables show finished, failed and still running jobs as such."""

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        if in_multirun():
            write_running_marker(Path(config.hydra.runtime.output_dir))

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        hydra_cfg = config.hydra
        if not in_multirun():
            return
        job_dir = Path(hydra_cfg.runtime.output_dir)
        remove_running_marker(job_dir)
        if job_return.status == JobStatus.FAILED and not has_error(job_dir):
            error = job_return._return_value
            text = (
                "".join(traceback.format_exception(error)) if isinstance(error, BaseException) else str(error)
            )
            write_error(job_dir, text)
        self._report(Path(hydra_cfg.sweep.dir))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._report(Path(config.hydra.sweep.dir))

    @staticmethod
    def _report(sweep_dir: Path) -> None:
        try:
            aggregate_sweep(sweep_dir)
        except Exception:
            log.exception("could not aggregate the sweep in %s (run epn-report %s)", sweep_dir, sweep_dir)
