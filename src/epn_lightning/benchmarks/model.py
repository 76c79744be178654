"""Model throughput benchmarks on synthetic batches: training samples/s and inference latency/memory.

`synthetic_batch` builds a TrajectoryBatch of realistic size and plausible highway motion
(targets and neighbours moving along +y at 5-30 m/s, neighbours in distinct grid cells, the
ego one of them); tests use it too.
"""

import contextlib
import resource
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from epn_lightning import units
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.config import GridConfig
from epn_lightning.models.module import TrajectoryModule


def _steps(first: int, last: int, dt: float) -> torch.Tensor:
    return torch.arange(first, last + 1, dtype=torch.float32) * dt  # (T,)


def synthetic_batch(
    batch_size: int = 64,
    neighbours_per_sample: int = 15,
    history_steps: int = 15,
    future_steps: int = 25,
    grid: GridConfig | None = None,
    sample_rate_hz: float = units.SAMPLE_RATE_HZ,
    seed: int = 0,
) -> TrajectoryBatch:
    """A random but physically plausible batch; neighbour 0 of every sample is its ego."""
    grid = grid or GridConfig()
    cells = grid.num_cells
    n_nbr = min(neighbours_per_sample, cells - 1)
    if n_nbr < 1:
        raise ValueError("need at least one neighbour (the ego) per sample")
    gen = torch.Generator().manual_seed(seed)
    b, dt = batch_size, 1.0 / sample_rate_hz
    t_hist = _steps(1 - history_steps, 0, dt)  # (Th,)
    t_fut = _steps(1, future_steps, dt)  # (Tf,)

    def motion(count: int) -> tuple[torch.Tensor, torch.Tensor]:
        vel = torch.stack(
            [0.3 * torch.randn(count, generator=gen), 5.0 + 25.0 * torch.rand(count, generator=gen)], dim=-1
        )  # (M, 2)
        acc = torch.stack([0.05 * torch.randn(count, generator=gen), torch.randn(count, generator=gen)], -1)
        return vel, acc

    def path(vel: torch.Tensor, acc: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return (
            vel.unsqueeze(1) * t.view(1, -1, 1) + 0.5 * acc.unsqueeze(1) * t.view(1, -1, 1) ** 2
        )  # (M, T, 2)

    def speed_accel(
        vel: torch.Tensor, acc: torch.Tensor, t: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        v = vel.unsqueeze(1) + acc.unsqueeze(1) * t.view(1, -1, 1)  # (M, T, 2)
        return v.norm(dim=-1), acc[:, 1:2].expand(-1, t.numel()).contiguous()  # (M, T) each

    vel, acc = motion(b)
    hist_speed, hist_accel = speed_accel(vel, acc, t_hist)

    score = torch.rand(b, cells, generator=gen)  # (B, H*W)
    score[:, grid.centre_cell] = -1.0  # the target's own cell stays empty
    nbr_cell = score.argsort(dim=1, descending=True)[:, :n_nbr].reshape(-1)  # (N,)
    nbr_sample = torch.arange(b).repeat_interleave(n_nbr)  # (N,)
    rows, cols = nbr_cell // grid.cols, nbr_cell % grid.cols
    offset = torch.stack(
        [(cols - grid.cols // 2) * grid.cell_width_m, (rows - grid.rows // 2) * grid.cell_length_m], dim=-1
    ).float()  # (N, 2) position at t relative to the target
    n_vel, n_acc = motion(nbr_cell.numel())
    nbr_hist = offset.unsqueeze(1) + path(n_vel, n_acc, t_hist) - path(vel, acc, t_hist)[nbr_sample]
    nbr_speed, nbr_accel = speed_accel(n_vel, n_acc, t_hist)
    first_seen = torch.randint(0, history_steps, (nbr_cell.numel(),), generator=gen)
    first_seen = torch.where(torch.rand(nbr_cell.numel(), generator=gen) < 0.8, 0, first_seen)  # (N,)
    nbr_valid = torch.arange(history_steps).unsqueeze(0) >= first_seen.unsqueeze(1)  # (N, Th)
    invalid = (~nbr_valid).unsqueeze(-1)
    nbr_hist = nbr_hist.masked_fill(invalid, 0.0)
    nbr_speed = nbr_speed.masked_fill(~nbr_valid, 0.0)
    nbr_accel = nbr_accel.masked_fill(~nbr_valid, 0.0)

    ego = torch.arange(b) * n_nbr  # (B,) neighbour 0 of every sample
    plan = (
        offset[ego].unsqueeze(1) + path(n_vel[ego], n_acc[ego], t_fut) - path(vel, acc, t_fut)
    )  # (B, Tf, 2)
    return TrajectoryBatch(
        hist=path(vel, acc, t_hist),
        hist_speed=hist_speed,
        hist_accel=hist_accel,
        fut=path(vel, acc, t_fut),
        nbr_hist=nbr_hist,
        nbr_speed=nbr_speed,
        nbr_accel=nbr_accel,
        nbr_valid=nbr_valid,
        nbr_sample=nbr_sample,
        nbr_cell=nbr_cell,
        plan=plan,
        ego_cell=nbr_cell[ego].clone(),
        lat_label=torch.randint(0, 3, (b,), generator=gen),
        lon_label=torch.randint(0, 2, (b,), generator=gen),
        recording=torch.zeros(b, dtype=torch.int64),
        target_id=torch.arange(b, dtype=torch.int64),
        ego_id=torch.arange(b, dtype=torch.int64) + 1000,
        frame=torch.full((b,), 100, dtype=torch.int64),
        relation=torch.randint(0, 4, (b,), generator=gen),
        ego_hist=nbr_hist[ego].clone(),
        ego_speed=nbr_speed[ego, -1].clone(),
    )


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


def _module(variant: str, k: int, device: torch.device, grid: GridConfig) -> TrajectoryModule:
    return TrajectoryModule(variant, grid_rows=grid.rows, grid_cols=grid.cols, k=k).to(device)


PRECISIONS: tuple[str, ...] = ("32", "bf16")
"""Benchmarked precisions: float32, and bfloat16 autocast (what `trainer.precision=bf16-mixed` runs)."""


def autocast(precision: str, device: torch.device) -> contextlib.AbstractContextManager[Any]:
    """The autocast context of a precision: none for "32", bfloat16 autocast for "bf16"."""
    if precision == "32":
        return contextlib.nullcontext()
    if precision == "bf16":
        return torch.autocast(device.type, dtype=torch.bfloat16)
    raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")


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
) -> dict[str, Any]:
    """Training throughput (forward + backward + Adam step), median samples/s over `repeats`.

    The top-level `train_samples_per_s` is float32 on the synthetic batch (the key earlier
    versions printed); `by_precision.<p>.<batch>` has every precision on the synthetic and,
    if given, the real batch.
    """
    dev = _device(device)
    grid = GridConfig()
    torch.manual_seed(seed)
    model = _module(variant, 6, dev, grid).train()
    if not model.has_trainable_parameters:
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
                optimizer.zero_grad(set_to_none=True)
                with autocast(precision, dev):
                    loss, _ = model.compute_loss(batch)
                loss.backward()
                optimizer.step()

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
) -> dict[str, Any]:
    """Inference latency p50/p95 (ms) per batch size with k modes, and peak memory (MB).

    The top-level `latency` is float32 on synthetic batches (earlier versions' keys);
    `by_precision.<p>.<synthetic|real>.latency.batch_<n>` has every precision, and the first
    n samples of the real batch where one is given.
    """
    dev = _device(device)
    grid = GridConfig()
    torch.manual_seed(seed)
    model = _module(variant, k, dev, grid).eval()
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    by_precision: dict[str, dict[str, Any]] = {}
    with torch.no_grad():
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

                    times = [s * 1e3 for s in _timed(work, dev, warmup, iterations)]
                    q = torch.tensor(times).quantile(torch.tensor([0.5, 0.95])).tolist()
                    latency[f"batch_{size}"] = {"p50_ms": q[0], "p95_ms": q[1]}
                by_precision[precision][name] = {"latency": latency}
    peak, how = _peak_memory_mb(dev)
    return {
        "variant": variant,
        "device": str(dev),
        "k": model.num_modes,
        "neighbours_per_sample": neighbours_per_sample,
        "latency": by_precision[precisions[0]]["synthetic"]["latency"],
        "by_precision": by_precision,
        "peak_memory_mb": peak,
        "peak_memory_source": how,
        "torch_threads": torch.get_num_threads(),
    }
