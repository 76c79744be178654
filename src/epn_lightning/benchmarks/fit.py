"""`epn-bench fit`: samples/s of a real `trainer.fit` on the bundled sample, as `epn-train` runs it.

The run is composed from conf/train.yaml like `epn-train` (Lightning, the CSV logger, the
callbacks, the DataLoader), limited to a fixed number of training batches and no validation,
in a temporary run directory; the cache is the one `epn-train` uses from this directory
(`.cache/epn`, or `$EPN_ROOT` / `$EPN_CACHE_DIR`). The rate counts the batches after
`warmup`, from the start of the first counted batch to the end of the last, so the loader's
work between batches is included.

With `profile`, each counted batch is also split at Lightning's hooks (`StepPhases`) into
forward and loss, backward, the optimiser's update and the time between batches, and the
loader is timed alone over as many batches: what is left between batches is Lightning's.
"""

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from epn_lightning.hydra_app import CONFIG_DIR, build_callbacks, build_loggers, build_trainer

WARMUP_BATCHES = 5
"""Training batches `run_fit_benchmark` runs before it counts (one-off costs of the first steps)."""

PHASES = ("between_batches", "forward_loss", "backward", "after_backward", "optimizer_and_batch_end")
"""A training batch's phases, in order, as `StepPhases` splits them."""


class StepPhases(pl.Callback):
    """Wall-clock times of every training batch at Lightning's hooks: the time since the last
    batch ended (the loader, Lightning's logging and loop), the training step (forward, loss,
    logging, zero_grad), backward, what follows it (closure, clipping) and the optimiser's step
    with the other callbacks' batch-end hooks (this callback's runs after theirs)."""

    def __init__(self) -> None:
        self.marks: list[dict[str, float]] = []
        self._last_end: float | None = None

    def _mark(self, name: str) -> None:
        self.marks[-1][name] = time.perf_counter()

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: Any, batch: Any, batch_idx: int) -> None:
        self.marks.append({"previous_end": self._last_end or float("nan"), "start": time.perf_counter()})

    def on_before_backward(self, trainer: pl.Trainer, pl_module: Any, loss: Any) -> None:
        self._mark("before_backward")

    def on_after_backward(self, trainer: pl.Trainer, pl_module: Any) -> None:
        self._mark("after_backward")

    def on_before_optimizer_step(self, trainer: pl.Trainer, pl_module: Any, optimizer: Any) -> None:
        self._mark("before_optimizer")

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: Any, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        self._mark("end")
        self._last_end = self.marks[-1]["end"]

    def phases_ms(self, first: int) -> dict[str, list[float]]:
        """Each phase's milliseconds per batch, from batch `first` (at least 1) on."""
        bounds = ("previous_end", "start", "before_backward", "after_backward", "before_optimizer", "end")
        out: dict[str, list[float]] = {name: [] for name in PHASES}
        for mark in self.marks[max(first, 1) :]:  # the first batch has no previous end
            for name, (a, b) in zip(PHASES, zip(bounds, bounds[1:], strict=False), strict=True):
                out[name].append((mark[b] - mark[a]) * 1e3)
        return out


def loader_ms(loader: Any, batches: int) -> list[float]:
    """Milliseconds of each of `batches` batches drawn from `loader` alone (no model)."""
    times: list[float] = []
    iterator = iter(loader)
    for _ in range(batches):
        start = time.perf_counter()
        try:
            next(iterator)
        except StopIteration:
            break
        times.append((time.perf_counter() - start) * 1e3)
    return times


def phase_table(phases: dict[str, list[float]], loader: list[float]) -> dict[str, dict[str, float | None]]:
    """Median and mean ms per batch of each phase, its share of the mean batch, and the
    between-batch time split into the loader (timed alone) and Lightning's own work."""
    means = {name: statistics.fmean(values) for name, values in phases.items()}
    batch = sum(means.values())
    table: dict[str, dict[str, float | None]] = {
        name: {"median_ms": statistics.median(values), "mean_ms": means[name], "share": means[name] / batch}
        for name, values in phases.items()
    }
    if loader:
        loader_mean = statistics.fmean(loader)
        lightning = means["between_batches"] - loader_mean
        table["loader_alone"] = {
            "median_ms": statistics.median(loader),
            "mean_ms": loader_mean,
            "share": loader_mean / batch,
        }
        table["lightning_between_batches"] = {
            "median_ms": None,
            "mean_ms": lightning,
            "share": lightning / batch,
        }
    table["batch"] = {"median_ms": None, "mean_ms": batch, "share": 1.0}
    return table


def format_phase_table(table: dict[str, dict[str, float | None]]) -> str:
    """`phase_table` as aligned text lines: phase, median ms, mean ms, share of the batch."""
    lines = [f"{'phase':<28}{'median ms':>10}{'mean ms':>10}{'share':>8}"]
    for name, row in table.items():
        median = "" if row["median_ms"] is None else f"{row['median_ms']:.2f}"
        lines.append(f"{name:<28}{median:>10}{row['mean_ms'] or 0.0:>10.2f}{row['share'] or 0.0:>8.1%}")
    return "\n".join(lines)


class BatchClock(pl.Callback):
    """Wall-clock start and end of every training batch."""

    def __init__(self) -> None:
        self.starts: list[float] = []
        self.ends: list[float] = []
        self.sizes: list[int] = []

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: Any, batch: Any, batch_idx: int) -> None:
        self.starts.append(time.perf_counter())
        self.sizes.append(int(batch.batch_size))

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: Any, outputs: Any, batch: Any, batch_idx: int
    ) -> None:
        self.ends.append(time.perf_counter())


def run_fit_benchmark(
    dataset: str = "highd",
    variant: str = "epn",
    batches: int = 60,
    warmup: int = WARMUP_BATCHES,
    precision: str = "32-true",
    overrides: tuple[str, ...] = (),
    seed: int = 42,
    profile: bool = False,
) -> dict[str, Any]:
    """samples/s of `trainer.fit` over `batches` training batches (the first `warmup` not
    counted); with `profile`, also the `phase_table` of the counted batches (key `profile`)."""
    if batches <= warmup:
        raise ValueError(f"batches ({batches}) must exceed warmup ({warmup})")
    with tempfile.TemporaryDirectory(prefix="epn-bench-fit-") as run_dir:
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose(
                "train",
                overrides=[
                    f"data={dataset}",
                    f"model={variant}",
                    f"seed={seed}",
                    "logger=csv",
                    f"paths.root_dir={Path.cwd()}",
                    f"paths.output_dir={run_dir}",
                    f"paths.log_dir={run_dir}",
                    f"trainer.limit_train_batches={batches}",
                    "trainer.limit_val_batches=0",
                    "trainer.num_sanity_val_steps=0",
                    "trainer.max_epochs=1",
                    "callbacks.progress_bar.refresh_rate=0",
                    f"++trainer.precision={precision}",
                    "test_after_fit=false",
                    *overrides,
                ],
            )
        pl.seed_everything(seed)
        datamodule = instantiate(cfg.data)
        datamodule.setup()
        model = instantiate(cfg.model)
        clock = BatchClock()
        phases = StepPhases()
        extra = [clock, phases] if profile else [clock]
        trainer = build_trainer(cfg, build_loggers(cfg), [*build_callbacks(cfg), *extra])
        trainer.fit(model, datamodule=datamodule)
        loader = loader_ms(datamodule.train_dataloader(), batches) if profile else []
    counted = range(warmup, len(clock.ends))
    seconds = clock.ends[-1] - clock.starts[warmup]
    samples = sum(clock.sizes[i] for i in counted)
    per_batch = [clock.ends[i] - clock.starts[i] for i in counted]
    figures: dict[str, Any] = {
        "dataset": dataset,
        "variant": variant,
        "precision": precision,
        "overrides": list(overrides),
        "batches_counted": len(counted),
        "fit_samples_per_s": samples / seconds,
        "step_median_ms": statistics.median(per_batch) * 1e3,
    }
    if profile:
        figures["profile"] = phase_table(phases.phases_ms(warmup), loader[warmup:])
    return figures
