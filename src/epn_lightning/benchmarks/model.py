"""Model throughput benchmarks on synthetic batches: training samples/s and inference latency/memory.

The synthetic batches come from `epn_lightning.testing.synthetic_batch` (shared with the tests).
"""

import contextlib
import resource
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from epn_lightning.benchmarks import PRECISIONS
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.config import GridConfig
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.testing import synthetic_batch


def _device(device: str | None) -> torch.device:
    return torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _peak_memory_mb(device: torch.device) -> tuple[float, str]:
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20, "torch.cuda.max_memory_allocated"
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "process maxrss (getrusage)"


def _timed(
    work: Callable[[], object], dev: torch.device, warmup: int, repeats: int, calls: int = 1
) -> list[float]:
    """Wall seconds of `calls` calls of `work`, once per repeat, after `warmup` untimed calls."""
    for _ in range(warmup):
        work()
    seconds = []
    for _ in range(repeats):
        _sync(dev)
        start = time.perf_counter()
        for _ in range(calls):
            work()
        _sync(dev)
        seconds.append(time.perf_counter() - start)
    return seconds


def _module(
    variant: str,
    k: int,
    device: torch.device,
    grid: GridConfig,
    compile: bool = False,
    net: dict[str, Any] | None = None,
) -> TrajectoryModule:
    """An untrained module of `variant`, with `net` (model.net settings, `--net`) on its defaults."""
    module = TrajectoryModule(
        variant, grid_rows=grid.rows, grid_cols=grid.cols, k=k, compile=compile, net=net
    )
    return module.to(device)


def first_call_ms(work: Callable[[], object], dev: torch.device) -> float:
    """Wall milliseconds of one call of `work` (the first: it compiles under model.compile)."""
    return _timed(work, dev, 0, 1)[0] * 1e3


def autocast(precision: str, device: torch.device) -> contextlib.AbstractContextManager[Any]:
    """The autocast context of a precision: none for "32", bfloat16 autocast for "bf16"."""
    if precision == "32":
        return contextlib.nullcontext()
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")


def train_step(
    model: TrajectoryModule,
    optimizer: torch.optim.Optimizer,
    batch: TrajectoryBatch,
    precision: str,
    device: torch.device,
) -> None:
    """One training step on `batch`: forward and loss under `precision`'s autocast, backward,
    optimizer step."""
    optimizer.zero_grad(set_to_none=True)
    with autocast(precision, device):
        loss, _ = model.compute_loss(batch)
    loss.backward()
    optimizer.step()


def bundled_batch(
    dataset: str = "ngsim", batch_size: int = 64, seed: int = 0, cache_dir: str = ".cache/epn"
) -> TrajectoryBatch:
    """A training batch of the bundled SIMULATED sample, as the shuffled train loader yields it
    (its real neighbour counts). Builds the sample's cache under `cache_dir` if missing."""
    from epn_lightning.data.datamodule import HighDDataModule, NGSIMDataModule

    modules = {"ngsim": NGSIMDataModule, "highd": HighDDataModule}
    if dataset not in modules:
        raise ValueError(f"dataset must be one of {sorted(modules)}, got {dataset!r}")
    datamodule = modules[dataset](cache_dir=cache_dir, batch_size=batch_size, shuffle_seed=seed)
    datamodule.setup()
    return next(iter(datamodule.train_dataloader()))


def _batches(
    batch_size: int, neighbours_per_sample: int, grid: GridConfig, seed: int, real: TrajectoryBatch | None
) -> dict[str, TrajectoryBatch]:
    batches = {"synthetic": synthetic_batch(batch_size, neighbours_per_sample, grid=grid, seed=seed)}
    if real is not None:
        batches["real"] = real
    return batches


def _neighbours_per_sample(batch: TrajectoryBatch) -> float:
    return batch.nbr_sample.numel() / batch.batch_size


def run_train_benchmark(
    variant: str = "epn",
    batch_size: int = 64,
    neighbours_per_sample: int = 15,
    steps: int = 10,
    repeats: int = 3,
    warmup: int = 2,
    device: str | None = None,
    seed: int = 0,
    precisions: tuple[str, ...] = PRECISIONS,
    real_batch: TrajectoryBatch | None = None,
    net: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Training throughput (forward + backward + Adam step), median samples/s over `repeats`.

    The top-level `train_samples_per_s` is float32 on the synthetic batch (the key earlier
    versions printed); `by_precision.<p>.<batch>` has every precision on the synthetic and,
    if given, the real batch.
    """
    dev = _device(device)
    grid = GridConfig()
    torch.manual_seed(seed)
    model = _module(variant, 6, dev, grid, net=net).train()
    if not model.trainable:
        raise ValueError(f"variant {variant!r} has no trainable parameters to benchmark")
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    batches = {
        name: b.to(dev)
        for name, b in _batches(batch_size, neighbours_per_sample, grid, seed, real_batch).items()
    }
    by_precision: dict[str, dict[str, Any]] = {}
    for precision in precisions:
        by_precision[precision] = {}
        for name, batch in batches.items():

            def step(batch: TrajectoryBatch = batch, precision: str = precision) -> None:
                train_step(model, optimizer, batch, precision, dev)

            seconds = _timed(step, dev, warmup, repeats, steps)
            rates = [steps * batch.batch_size / s for s in seconds]
            by_precision[precision][name] = {
                "train_samples_per_s": statistics.median(rates),
                "train_samples_per_s_repeats": rates,
                "neighbours_per_sample": _neighbours_per_sample(batch),
            }
    first = by_precision[precisions[0]]["synthetic"]
    return {
        "variant": variant,
        "net": dict(net or {}),
        "device": str(dev),
        "batch_size": batch_size,
        "neighbours_per_sample": neighbours_per_sample,
        "parameters": sum(p.numel() for p in model.parameters()),
        "train_samples_per_s": first["train_samples_per_s"],
        "train_samples_per_s_repeats": first["train_samples_per_s_repeats"],
        "by_precision": by_precision,
        "torch_threads": torch.get_num_threads(),
    }


def run_infer_benchmark(
    variant: str = "epn",
    batch_sizes: tuple[int, ...] = (1, 64),
    k: int = 6,
    neighbours_per_sample: int = 15,
    iterations: int = 30,
    warmup: int = 3,
    device: str | None = None,
    seed: int = 0,
    precisions: tuple[str, ...] = PRECISIONS,
    real_batch: TrajectoryBatch | None = None,
    compile: bool = False,
    net: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Inference latency p50/p95 (ms) per batch size with k modes, the first call's (ms; it
    compiles under `compile`, model.compile), and peak memory (MB).

    The top-level `latency` is float32 on synthetic batches (earlier versions' keys);
    `by_precision.<p>.<synthetic|real>.latency.batch_<n>` has every precision, and the first
    n samples of the real batch where one is given.
    """
    dev = _device(device)
    grid = GridConfig()
    torch.manual_seed(seed)
    model = _module(variant, k, dev, grid, compile, net).eval()
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    by_precision: dict[str, dict[str, Any]] = {}
    with torch.inference_mode():  # as Lightning runs test and predict
        for precision in precisions:
            by_precision[precision] = {}
            sources = {"synthetic": None} | ({"real": real_batch} if real_batch is not None else {})
            for name, source in sources.items():
                latency: dict[str, dict[str, float]] = {}
                for size in batch_sizes:
                    if source is None:
                        batch = synthetic_batch(size, neighbours_per_sample, grid=grid, seed=seed)
                    else:
                        batch = source.select(torch.arange(min(size, source.batch_size)))
                    batch = batch.to(dev)

                    def work(batch: TrajectoryBatch = batch, precision: str = precision) -> None:
                        with autocast(precision, dev):
                            model(batch)

                    first = first_call_ms(work, dev)
                    times = [s * 1e3 for s in _timed(work, dev, warmup, iterations)]
                    q = torch.tensor(times).quantile(torch.tensor([0.5, 0.95])).tolist()
                    latency[f"batch_{size}"] = {"p50_ms": q[0], "p95_ms": q[1], "first_call_ms": first}
                by_precision[precision][name] = {"latency": latency}
    peak, how = _peak_memory_mb(dev)
    return {
        "variant": variant,
        "net": dict(net or {}),
        "device": str(dev),
        "k": model.num_modes,
        "neighbours_per_sample": neighbours_per_sample,
        "latency": by_precision[precisions[0]]["synthetic"]["latency"],
        "by_precision": by_precision,
        "peak_memory_mb": peak,
        "peak_memory_source": how,
        "torch_threads": torch.get_num_threads(),
        "compile": compile,
    }
