"""samples/s of a real `trainer.fit` on the bundled highD sample, for whichever epn_lightning is
on PYTHONPATH (an older checkout too):

    PYTHONPATH=<checkout>/src python scripts/fit_side_by_side.py NAME BATCHES [overrides...]

The first 5 batches are not counted; the cache goes to ./.cache/epn-fit-NAME."""

import json
import sys
import tempfile
import time
from pathlib import Path

import lightning.pytorch as pl
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from epn_lightning import hydra_app

impl, batches, warm = sys.argv[1], int(sys.argv[2]), 5
extra = sys.argv[3:]


class Clock(pl.Callback):
    def __init__(self):
        self.s, self.e, self.n = [], [], []

    def on_train_batch_start(self, t, m, b, i):
        self.s.append(time.perf_counter())
        self.n.append(b.batch_size)

    def on_train_batch_end(self, t, m, o, b, i):
        self.e.append(time.perf_counter())


with tempfile.TemporaryDirectory() as d:
    with initialize_config_dir(config_dir=hydra_app.CONFIG_DIR, version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                f"paths.root_dir={d}",
                f"paths.output_dir={d}",
                f"paths.log_dir={d}",
                f"paths.cache_dir={Path.cwd() / '.cache' / ('epn-fit-' + impl)}",
                "logger=csv",
                f"trainer.limit_train_batches={batches}",
                "trainer.limit_val_batches=0",
                "trainer.num_sanity_val_steps=0",
                "trainer.max_epochs=1",
                "callbacks.progress_bar.refresh_rate=0",
                "test_after_fit=false",
                "seed=42",
                *extra,
            ],
        )
    pl.seed_everything(42)
    dm = instantiate(cfg.data)
    dm.setup()
    model = instantiate(cfg.model)
    clock = Clock()
    cbs = [*hydra_app.build_callbacks(cfg), clock]
    if hasattr(hydra_app, "build_trainer"):
        trainer = hydra_app.build_trainer(cfg, hydra_app.build_loggers(cfg), cbs)
    else:
        trainer = instantiate(cfg.trainer, logger=hydra_app.build_loggers(cfg), callbacks=cbs)
    trainer.fit(model, datamodule=dm)
n = sum(clock.n[warm:])
sec = clock.e[-1] - clock.s[warm]
print(json.dumps({"impl": impl, "extra": extra, "fit_samples_per_s": round(n / sec, 1)}))
