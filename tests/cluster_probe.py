"""A callback for the cluster tests: holds a job at the start of its second epoch, after
checkpoints/last.ckpt holds the first, so that a test can interrupt it there."""

import os
import time
from pathlib import Path

import lightning.pytorch as pl


class HoldAtSecondEpoch(pl.Callback):
    """While `flag` exists, the first job to reach epoch 1 writes `<pid> <run dir>` to
    `<flag>.held` and waits there; the other jobs, later attempts and runs without the flag go on."""

    def __init__(self, flag: str) -> None:
        self.flag = Path(flag)

    def on_train_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.current_epoch < 1 or not self.flag.exists():
            return
        try:
            with self.flag.with_suffix(".held").open("x") as held:
                held.write(f"{os.getpid()} {trainer.default_root_dir}")
        except FileExistsError:
            return
        while self.flag.exists():
            time.sleep(0.05)
