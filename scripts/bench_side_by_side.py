"""Speed of whichever epn_lightning is on PYTHONPATH, so that an older checkout can be measured
beside this one (`epn-bench` itself needs the current code):

    PYTHONPATH=<checkout>/src python scripts/bench_side_by_side.py NAME [THREADS] [PRECISIONS]

Prints one JSON line: wall-clock medians of a training step (samples/s) and of inference at
batch 64 and 1 (ms; under torch.no_grad, and batch 1 also under torch.inference_mode: `im`),
float32 and bfloat16 autocast (PRECISIONS: 32,bf16 by default), on a synthetic 15-neighbour
batch and on a training batch of the bundled NGSIM-format sample (cached under
./.cache/epn-bench)."""

import contextlib
import json
import statistics
import sys
import time

import torch

torch.set_num_threads(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
from epn_lightning.models.module import TrajectoryModule

try:
    from epn_lightning.testing import synthetic_batch
except ImportError:
    from epn_lightning.benchmarks.model import synthetic_batch
from epn_lightning.data.datamodule import NGSIMDataModule

cache = ".cache/epn-bench"


def real():
    dm = NGSIMDataModule(cache_dir=cache, batch_size=64, shuffle_seed=0)
    dm.setup()
    return next(iter(dm.train_dataloader()))


def ac(p):
    return contextlib.nullcontext() if p == "32" else torch.autocast("cpu", dtype=torch.bfloat16)


def med(work, n, warm=3):
    for _ in range(warm):
        work()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        work()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


torch.manual_seed(0)
model = TrajectoryModule("epn")
opt = model.configure_optimizers()
batches = {"synthetic": synthetic_batch(64, 15), "real": real()}
out = {"impl": sys.argv[1]}
for p in (sys.argv[3] if len(sys.argv) > 3 else "32,bf16").split(","):
    for name, b in batches.items():

        def step():
            opt.zero_grad(set_to_none=True)
            with ac(p):
                loss, _ = model.compute_loss(b)
            loss.backward()
            opt.step()

        model.train()
        out[f"train_samples_per_s {p} {name}"] = 64 / med(step, 15)
        model.eval()
        b1 = b.select(torch.arange(1))
        with torch.no_grad():

            def inf64():
                with ac(p):
                    model(b)

            def inf1():
                with ac(p):
                    model(b1)

            out[f"infer64_ms {p} {name}"] = 1e3 * med(inf64, 25)
            out[f"infer1_ms {p} {name}"] = 1e3 * med(inf1, 40)
        with torch.inference_mode():
            out[f"infer1_im_ms {p} {name}"] = 1e3 * med(inf1, 40)
print(json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in out.items()}))
