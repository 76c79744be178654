"""A refused run leaves no dated run directory behind: the one Hydra made for it is moved to
`<paths.log_dir>/refused/<task>_<name>`, with its error.txt and composed config. Every Hydra
console script does this through `errors.reports_user_errors` (`set_aside_refused_run`).

Only a run directory Hydra chose (the default `hydra.run.dir`) that holds nothing but this
attempt's records is moved; a directory the user named and a resumed run's keep their error.txt
where they are (so the next attempt may reuse them), and a multirun job's is a FAILED row of its
sweep.
"""

import os
import shutil
from pathlib import Path
from typing import Any

from epn_lightning.run_claim import release
from epn_lightning.runs import ERROR_FILE, HYDRA_DIR, WANDB_RUN_ID_FILE, write_error

REFUSED_DIR = "refused"


def attempt_only(run_dir: Path, job_name: str) -> bool:
    """True when `run_dir` holds only what a refused attempt writes: Hydra's `.hydra/`, the job
    log `<job_name>.log`, error.txt, the wandb run id chosen for it and empty directories (a
    logger's, made before it logged)."""
    allowed = {HYDRA_DIR, f"{job_name}.log", ERROR_FILE, WANDB_RUN_ID_FILE}

    def empty_tree(path: Path) -> bool:
        return path.is_dir() and not path.is_symlink() and all(empty_tree(p) for p in path.iterdir())

    return run_dir.is_dir() and all(e.name in allowed or empty_tree(e) for e in run_dir.iterdir())


def set_aside(run_dir: Path, log_dir: Path, task: str, job_name: str) -> Path | None:
    """Move a refused attempt's `run_dir` to `<log_dir>/refused/<task>_<name>` (a free name);
    returns where it went, or None when it holds more than the attempt's records."""
    if not attempt_only(run_dir, job_name):
        return None
    target_dir = log_dir / REFUSED_DIR
    target_dir.mkdir(parents=True, exist_ok=True)
    target = target_dir / f"{task}_{run_dir.name}"
    suffix = 1
    while target.exists():
        target = target_dir / f"{task}_{run_dir.name}_{suffix}"
        suffix += 1
    release(run_dir)  # its claim file beside it goes too
    shutil.move(os.fspath(run_dir), os.fspath(target))
    for parent in run_dir.parents:  # the dated directory's own parents, left empty (train/<data>/...)
        if parent == log_dir or log_dir not in parent.parents:
            break
        try:
            parent.rmdir()
        except OSError:
            break
    return target


def hydra_chose_run_dir() -> bool:
    """True in a single Hydra run whose `hydra.run.dir` is the config's default (not overridden)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return False
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode == RunMode.MULTIRUN:
        return False
    return not any(str(o).split("=", 1)[0].lstrip("+~") == "hydra.run.dir" for o in hydra_cfg.overrides.hydra)


def set_aside_refused_run(cfg: Any, message: str) -> Path | None:
    """For a refused single Hydra run: record `message` in its directory's error.txt if the
    command did not (a later attempt may then reuse the directory: run_claim.earlier_records),
    and, where Hydra chose the directory, move it under `<paths.log_dir>/refused/`. Returns where
    it went, or None (not moved)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import DictConfig, OmegaConf

    if not isinstance(cfg, DictConfig) or not HydraConfig.initialized():
        return None
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode == RunMode.MULTIRUN or hydra_cfg.output_subdir is None:
        return None  # a sweep job is its sweep's FAILED row; no output_subdir: no run directory (epn-export)
    run_dir = Path(str(hydra_cfg.runtime.output_dir))
    if run_dir.is_dir() and not (run_dir / ERROR_FILE).exists():
        write_error(run_dir, message + "\n")
    log_dir = OmegaConf.select(cfg, "paths.log_dir", default=None)
    if log_dir is None or not hydra_chose_run_dir():
        return None
    task = str(OmegaConf.select(cfg, "task_name", default=None) or hydra_cfg.job.name)
    return set_aside(run_dir, Path(str(log_dir)), task, str(hydra_cfg.job.name))
