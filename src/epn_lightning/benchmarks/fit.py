"""`epn-bench fit`: samples/s of a real `trainer.fit` on the bundled sample, as `epn-train` runs it.

The run is composed from conf/train.yaml like `epn-train` (Lightning, the CSV logger, the
callbacks, the DataLoader), limited to a fixed number of training batches and no validation,
in a temporary run directory; the cache is the one `epn-train` uses from this directory
(`.cache/epn`, or `$EPN_ROOT` / `$EPN_CACHE_DIR`). The rate counts the batches after
`warmup`, from the start of the first counted batch to the end of the last, so the loader's
work between batches is included.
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
    warmup: int = 5,
    precision: str = "32-true",
    overrides: tuple[str, ...] = (),
    seed: int = 42,
) -> dict[str, Any]:
    """samples/s of `trainer.fit` over `batches` training batches (the first `warmup` not counted)."""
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
        trainer = build_trainer(cfg, build_loggers(cfg), [*build_callbacks(cfg), clock])
        trainer.fit(model, datamodule=datamodule)
    counted = range(warmup, len(clock.ends))
    seconds = clock.ends[-1] - clock.starts[warmup]
    samples = sum(clock.sizes[i] for i in counted)
    per_batch = [clock.ends[i] - clock.starts[i] for i in counted]
    return {
        "dataset": dataset,
        "variant": variant,
        "precision": precision,
        "overrides": list(overrides),
        "batches_counted": len(counted),
        "fit_samples_per_s": samples / seconds,
        "step_median_ms": statistics.median(per_batch) * 1e3,
    }
