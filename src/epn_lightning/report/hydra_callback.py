"""Hydra callback that keeps a sweep's tables current: after every job and at the end."""

import logging
import traceback
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from epn_lightning.report.cli import ERROR_FILE, RUNNING_FILE, aggregate_sweep, write_running_marker

log = logging.getLogger(__name__)


def _is_multirun(config: DictConfig) -> bool:
    return str(config.hydra.mode) == "RunMode.MULTIRUN"


class SweepReportCallback(Callback):
    """Marks running jobs, records failed ones in their directory and re-aggregates the sweep
    after each job, so the tables show finished, failed and still running jobs as such."""

    def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
        if _is_multirun(config):
            write_running_marker(Path(config.hydra.runtime.output_dir))

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        hydra_cfg = config.hydra
        if not _is_multirun(config):
            return
        job_dir = Path(hydra_cfg.runtime.output_dir)
        (job_dir / RUNNING_FILE).unlink(missing_ok=True)
        if job_return.status == JobStatus.FAILED and not (job_dir / ERROR_FILE).exists():
            error = job_return._return_value
            text = (
                "".join(traceback.format_exception(error)) if isinstance(error, BaseException) else str(error)
            )
            (job_dir / ERROR_FILE).write_text(text)
        self._report(Path(hydra_cfg.sweep.dir))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self._report(Path(config.hydra.sweep.dir))

    @staticmethod
    def _report(sweep_dir: Path) -> None:
        try:
            aggregate_sweep(sweep_dir)
        except Exception:
            log.exception("could not aggregate the sweep in %s (run epn-report %s)", sweep_dir, sweep_dir)
