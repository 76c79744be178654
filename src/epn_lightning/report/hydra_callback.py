"""Hydra callback that keeps a sweep's tables current: after every job and at the end."""

import logging
import traceback
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from epn_lightning.report.cli import ERROR_FILE, aggregate_sweep

log = logging.getLogger(__name__)


class SweepReportCallback(Callback):
    """Records failed jobs in their directory and re-aggregates the sweep after each job."""

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        hydra_cfg = config.hydra
        if str(hydra_cfg.mode) != "RunMode.MULTIRUN":
            return
        job_dir = Path(hydra_cfg.runtime.output_dir)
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
