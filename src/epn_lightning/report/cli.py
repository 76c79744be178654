"""`epn-report SWEEP_DIR`: Table 4, Table 1 and an RMSE-over-horizon figure from a Hydra multirun."""

import argparse
import re
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

from omegaconf import OmegaConf

from epn_lightning.atomic import atomic_write_text
from epn_lightning.errors import UserError, reports_user_errors
from epn_lightning.quiet import setup_console
from epn_lightning.report.breakdown import sweep_breakdown_table
from epn_lightning.report.metrics_json import MetricsFileError, read_metrics_json
from epn_lightning.report.seed_tables import paired_table, seed_groups, seed_table
from epn_lightning.report.sweep_rows import SweepRow, setting_label, sort_rows
from epn_lightning.report.tables import table1, table4
from epn_lightning.runs import (
    METRICS_FILE,
    failure_reason,
    has_error,
    is_hydra_run,
    metrics_path,
    running_since,
    saved_config,
    saved_overrides,
)

OUTPUTS = ("table4.md", "table4.csv", "table1.md", "rmse_over_horizon.png")
SEED_OUTPUTS = ("seeds.md", "seeds.csv")
"""Written besides OUTPUTS when some variant ran more than once (several seeds)."""
PAIRED_OUTPUTS = ("paired.md", "paired.csv")
"""Written besides OUTPUTS when two methods ran with at least two seeds in common."""
BREAKDOWN_OUTPUTS = ("breakdown.md", "breakdown.csv")
"""Written besides OUTPUTS when some job's metrics.json has a breakdown (mean ± std over seeds)."""


EVAL_VARIANT = "from_checkpoint"
"""`model.variant` in an epn-eval job's config (conf/eval.yaml): the checkpoint decides, and
metrics.json's `model` names it."""

_JOB_NAME = re.compile(r"(\d+)(?:_.*)?")


def _job_order(path: Path) -> tuple[int, int, str]:
    match = _JOB_NAME.fullmatch(path.name)
    return (0, int(match.group(1)), path.name) if match else (1, 0, path.name)


def find_jobs(sweep_dir: Path) -> list[Path]:
    """Job directories of a Hydra multirun (`<num>`, `<num>_<variant>` or holding `.hydra/`), by number."""
    jobs = [
        p
        for p in sweep_dir.iterdir()
        if p.is_dir()
        and not p.name.startswith(".")
        and (_JOB_NAME.fullmatch(p.name) is not None or is_hydra_run(p))
    ]
    return sorted(jobs, key=_job_order)


def _from_config(job: Path) -> tuple[str | None, int | None]:
    """(model.variant, seed) of the job's saved config, read once; None for what is missing or unreadable."""
    config = saved_config(job)
    if not config.is_file():
        return None, None
    try:
        cfg = OmegaConf.load(config)
        variant = OmegaConf.select(cfg, "model.variant", throw_on_resolution_failure=False)
        seed = OmegaConf.select(cfg, "seed", throw_on_resolution_failure=False)
    except Exception:  # an unreadable config falls back to the overrides
        return None, None
    return (None if variant is None else str(variant)), (seed if isinstance(seed, int) else None)


_OVERRIDE = re.compile(r"[+~]*([^=]+)=(.*)")
_NOT_A_SETTING = re.compile(r"model|model\.variant|seed|ckpt_path|hydra(\..*)?")
"""Override keys that are not part of a row's setting: the variant and seed have their own
columns, an evaluated checkpoint stands for its training run (as the seed does), hydra.* only
says how and where the job ran."""


def job_overrides(job: Path) -> dict[str, str]:
    """The job's command-line overrides (`.hydra/overrides.yaml`) as key -> value, in order;
    empty when the file is missing or unreadable."""
    overrides = saved_overrides(job)
    if not overrides.is_file():
        return {}
    try:
        entries = OmegaConf.to_container(OmegaConf.load(overrides))
    except Exception:  # an unreadable overrides file gives no overrides
        return {}
    found: dict[str, str] = {}
    for entry in entries if isinstance(entries, list) else []:
        match = _OVERRIDE.fullmatch(str(entry).strip())
        if match:
            found[match.group(1).strip()] = match.group(2).strip()
    return found


def _variant_from_overrides(overrides: dict[str, str]) -> str | None:
    return overrides.get("model.variant") or overrides.get("model")


def sweep_settings(overrides: Sequence[dict[str, str]]) -> list[str]:
    """Per job, the overrides whose value differs between jobs (other than model, seed, hydra.*),
    as `key=value` joined by spaces: what tells two runs of one variant apart besides the seed."""
    keys = {key for job in overrides for key in job if not _NOT_A_SETTING.fullmatch(key)}
    varying = sorted(key for key in keys if len({job.get(key) for job in overrides}) > 1)
    return [" ".join(f"{key}={job[key]}" for key in varying if key in job) for job in overrides]


def collect_row(job: Path, overrides: dict[str, str] | None = None, setting: str = "") -> SweepRow:
    """One SweepRow from a job directory: ok (metrics.json), running (a live marker) or failed.

    `overrides`: the job's `job_overrides`, if already read; `setting` (see `sweep_settings`) is
    appended to its label."""
    metrics, status = None, "failed"
    error = failure_reason(job)
    if error is None:
        try:
            metrics, status = read_metrics_json(metrics_path(job)), "ok"
        except MetricsFileError as err:
            error = str(err)
    elif not metrics_path(job).is_file() and not has_error(job):
        running, stopped = running_since(job)
        if running is not None:
            status, error = "running", running
        elif stopped is not None:
            error = stopped
    variant, seed = _from_config(job)
    if not variant or variant == EVAL_VARIANT:
        variant = _variant_from_overrides(job_overrides(job) if overrides is None else overrides)
    variant = variant or (str(metrics["model"]) if metrics and metrics.get("model") else f"job {job.name}")
    return SweepRow(variant, setting_label(variant, setting), status, metrics, error, job, seed, setting)


def _disambiguate(rows: list[SweepRow]) -> None:
    """Rows sharing a label (several seeds or datasets of one variant) get their seed appended,
    or the job name where the seed does not tell them apart."""
    counts = Counter(row.label for row in rows)
    seeds = Counter((row.label, row.seed) for row in rows)
    for row in rows:
        if counts[row.label] > 1:
            unique_seed = row.seed is not None and seeds[(row.label, row.seed)] == 1
            row.label = (
                f"{row.label} [seed {row.seed}]" if unique_seed else f"{row.label} [job {row.job_dir.name}]"
            )


def _horizon_seconds(key: str) -> float:
    return float(key.removesuffix("s"))


def _write_or_remove(sweep_dir: Path, names: Sequence[str], texts: Sequence[str] | None) -> None:
    """Write the optional outputs `names`, or remove earlier copies when there is nothing to write."""
    for number, name in enumerate(names):
        if texts is None:
            (sweep_dir / name).unlink(missing_ok=True)
        else:
            atomic_write_text(sweep_dir / name, texts[number])


def write_report(sweep_dir: Path, rows: Sequence[SweepRow]) -> str:
    """Write every output into `sweep_dir`; returns what to print: table4's Markdown, then the
    seeds and paired summaries when there are any."""
    from epn_lightning.report.figures import plot_rmse_over_horizon  # matplotlib: not for --help

    md4, csv4 = table4(rows)
    atomic_write_text(sweep_dir / "table4.md", md4)
    atomic_write_text(sweep_dir / "table4.csv", csv4)
    atomic_write_text(sweep_dir / "table1.md", table1(rows))
    seeds, paired = seed_table(rows), paired_table(rows)
    _write_or_remove(sweep_dir, SEED_OUTPUTS, seeds)
    _write_or_remove(sweep_dir, PAIRED_OUTPUTS, paired)
    _write_or_remove(sweep_dir, BREAKDOWN_OUTPUTS, sweep_breakdown(rows))
    ok = [row for row in sort_rows(rows) if row.status == "ok" and row.metrics is not None]
    keys = list(ok[0].metrics["rmse"].keys()) if ok else []
    curves = {row.label: [row.metrics["rmse"][k] for k in keys] for row in ok}
    plot_rmse_over_horizon(sweep_dir / "rmse_over_horizon.png", curves, [_horizon_seconds(k) for k in keys])
    return "\n".join([md4, *(summary[0] for summary in (seeds, paired) if summary is not None)])


def sweep_breakdown(rows: Sequence[SweepRow]) -> tuple[str, str] | None:
    """breakdown.md / .csv of a sweep: per variant and setting, mean ± std over its seeds."""
    groups = [
        (
            setting_label(group[0].variant, group[0].setting),
            str(group[0].metrics["protocol"]),
            [row.metrics for row in group],
        )
        for group in seed_groups(rows)
    ]
    return sweep_breakdown_table(groups)


class NoJobsError(UserError, FileNotFoundError):
    """A sweep directory without any job directory."""


def aggregate_sweep(sweep_dir: str | Path) -> tuple[list[SweepRow], str]:
    """Collect every job of `sweep_dir` and write the outputs there; returns (rows, the printed
    Markdown: table4, then seeds and paired summaries)."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise NoJobsError(sweep_dir, "a sweep directory", found="it is not a directory")
    jobs = find_jobs(sweep_dir)
    if not jobs:
        raise NoJobsError(
            sweep_dir,
            "Hydra multirun job directories (0/, 1_epn/, ... each with .hydra/config.yaml and metrics.json)",
            found="no job directories",
        )
    overrides = [job_overrides(job) for job in jobs]
    settings = sweep_settings(overrides)
    rows = [collect_row(*job) for job in zip(jobs, overrides, settings, strict=True)]
    _disambiguate(rows)
    return rows, write_report(sweep_dir, rows)


@reports_user_errors("epn-report")
def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 1 failed jobs with --strict, 2 no jobs)."""
    parser = argparse.ArgumentParser(
        prog="epn-report",
        description="Aggregate a Hydra multirun directory (one job per subdirectory, each with "
        f"{METRICS_FILE}) into {', '.join(OUTPUTS)}, written into SWEEP_DIR.",
    )
    parser.add_argument("sweep_dir", metavar="SWEEP_DIR", type=Path, help="the Hydra multirun directory")
    parser.add_argument("--strict", action="store_true", help="exit with status 1 when any job failed")
    args = parser.parse_args(argv)
    setup_console("epn-report")
    rows, md = aggregate_sweep(args.sweep_dir)
    print(md, end="")
    failed = [row for row in rows if row.status == "failed"]
    running = [row for row in rows if row.status == "running"]
    if failed:
        print(f"epn-report: {len(failed)} of {len(rows)} jobs failed", file=sys.stderr)
    if running:
        print(f"epn-report: {len(running)} of {len(rows)} jobs still running", file=sys.stderr)
    return 1 if (failed or running) and args.strict else 0


if __name__ == "__main__":
    raise SystemExit(main())
