"""Logger subclasses for behaviour Lightning's own loggers lack."""

import csv
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger as LightningCSVLogger
from lightning.pytorch.loggers import WandbLogger as LightningWandbLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment
from lightning.pytorch.loggers.utilities import _scan_checkpoints
from lightning.pytorch.utilities import rank_zero_only, rank_zero_warn
from torch import Tensor

from epn_lightning.atomic import atomic_write_text
from epn_lightning.runs import WANDB_RUN_ID_FILE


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


WANDB_RUN_DIR = re.compile(r"^run-\d{8}_\d{6}-(?P<id>[a-z0-9]+)$")
"""The directories wandb writes under `<save dir>/wandb/`, less `offline-`: `run-<date>_<time>-<id>`."""


def stored_wandb_run_id(run_dir: Path, save_dir: Path) -> str | None:
    """The wandb run id of `run_dir`: its wandb_run_id file, else the newest run wandb wrote
    under `<save_dir>/wandb/` (a run started before the file existed); None when neither."""
    try:
        stored = (run_dir / WANDB_RUN_ID_FILE).read_text().strip()
    except FileNotFoundError:
        stored = ""
    if stored:
        return stored
    wandb_dir = save_dir / "wandb"
    names = [p.name.removeprefix("offline-") for p in wandb_dir.iterdir()] if wandb_dir.is_dir() else []
    runs = sorted(name for name in names if WANDB_RUN_DIR.match(name))  # by date and time
    newest = WANDB_RUN_DIR.match(runs[-1]) if runs else None
    return newest.group("id") if newest else None


def wandb_run_id(run_dir: Path, save_dir: Path, resuming: bool, requested: str | None = None) -> str:
    """The id of this run's wandb run, recorded in `<run_dir>/wandb_run_id` (by rank zero): the
    stored one when `resuming` and there is one, else `requested` (`logger.wandb.id`), the id a
    wandb agent hands its run (WANDB_RUN_ID), or a new one."""
    from wandb.sdk.lib.runid import generate_id

    run_id = stored_wandb_run_id(run_dir, save_dir) if resuming and requested is None else None
    run_id = run_id or requested or os.environ.get("WANDB_RUN_ID") or generate_id()
    if rank_zero_only.rank == 0:
        atomic_write_text(run_dir / WANDB_RUN_ID_FILE, run_id + "\n")
    return run_id


CHECKPOINT_SETTINGS = (
    "monitor",
    "mode",
    "save_last",
    "save_top_k",
    "save_weights_only",
    "_every_n_train_steps",
)
"""The ModelCheckpoint settings in a checkpoint artifact's metadata (as Lightning's)."""


class WandbLogger(LightningWandbLogger):
    """Lightning's WandbLogger, with

    - `log_model` in offline mode too: wandb records the artifacts in the offline run and
      `wandb sync` uploads them (Lightning refuses the combination);
    - artifact aliases that tell the run's checkpoints apart: `best` for the best checkpoint of
      a callback with a `monitor`, `last` for the checkpoint of one without (checkpoints/last.ckpt),
      `latest` for the newest version, as Lightning's;
    - every checkpoint callback of the trainer logged at the end of a fit, not only those that
      saved during it, so a resumed run that saves no new best still logs the best it restored;
    - no `anonymous` setting passed to `wandb.init` unless given (wandb warns that it has no
      effect); `settings` (e.g. from a YAML mapping) passed as a plain dict.
    """

    def __init__(
        self,
        *args: Any,
        offline: bool = False,
        anonymous: bool | None = None,
        settings: Mapping[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        if settings is not None:
            kwargs["settings"] = dict(settings)
        super().__init__(*args, offline=False, anonymous=anonymous, **kwargs)
        self._offline = offline
        if anonymous is None:
            del self._wandb_init["anonymous"]

    def log_graph(self, model: Any, input_array: Any = None) -> None:
        """Lightning calls this at the start of every fit and test (`enable_autolog_hparams`, the
        default): remember the trainer's checkpoint callbacks (`log_model=True` logs them when
        the fit ends)."""
        trainer = getattr(model, "_trainer", None)
        if self._log_model is True and trainer is not None:
            for callback in trainer.checkpoint_callbacks:
                if isinstance(callback, ModelCheckpoint) and callback.save_top_k != -1:
                    self._checkpoint_callbacks[id(callback)] = callback

    def _scan_and_log_checkpoints(self, checkpoint_callback: ModelCheckpoint) -> None:
        import wandb

        monitored = checkpoint_callback.monitor is not None
        settings = {key: getattr(checkpoint_callback, key) for key in CHECKPOINT_SETTINGS}
        for mtime, path, score, _ in _scan_checkpoints(checkpoint_callback, self._logged_model_time):
            metadata = {
                "score": score.item() if isinstance(score, Tensor) else score,
                "original_filename": Path(path).name,
                type(checkpoint_callback).__name__: settings,
            }
            if not self._checkpoint_name:
                self._checkpoint_name = f"model-{self.experiment.id}"
            artifact = wandb.Artifact(name=self._checkpoint_name, type="model", metadata=metadata)
            artifact.add_file(path, name="model.ckpt", policy=self.add_file_policy)
            if not monitored:
                aliases = ["latest", "last"]
            elif path == checkpoint_callback.best_model_path:
                aliases = ["latest", "best"]
            else:
                aliases = ["latest"]
            self.experiment.log_artifact(artifact, aliases=aliases)
            self._logged_model_time[path] = mtime
