"""A Lightning callback for the DDP tests: every rank writes a digest of its parameters."""

import hashlib
from pathlib import Path

import lightning.pytorch as pl


class ParameterDigest(pl.Callback):
    """At the end of fit, rank r writes `<out_dir>/params-rank<r>.txt`: a sha256 over every
    parameter's bytes (identical files = identical weights on all ranks)."""

    def __init__(self, out_dir: str) -> None:
        self.out_dir = Path(out_dir)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        digest = hashlib.sha256()
        for name, param in sorted(pl_module.named_parameters()):
            digest.update(name.encode())
            digest.update(param.detach().cpu().contiguous().numpy().tobytes())
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / f"params-rank{trainer.global_rank}.txt").write_text(digest.hexdigest())
