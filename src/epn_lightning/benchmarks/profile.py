"""`epn-bench profile`: the top operators by self CPU time of one training step and one
inference call on a real batch of the bundled sample (torch.profiler)."""

from typing import Any

import torch
from torch.profiler import ProfilerActivity, profile

from epn_lightning.benchmarks.model import _device, autocast, bundled_batch, train_step
from epn_lightning.models.module import TrajectoryModule


def _table(prof: Any, rows: int, cuda: bool) -> str:
    sort = "self_cuda_time_total" if cuda else "self_cpu_time_total"
    return prof.key_averages().table(sort_by=sort, row_limit=rows)


def run_profile(
    variant: str = "epn",
    dataset: str = "ngsim",
    batch_size: int = 64,
    rows: int = 15,
    precision: str = "32",
    device: str | None = None,
    warmup: int = 3,
    compile: bool = False,
    net: dict[str, Any] | None = None,
) -> dict[str, str]:
    """Profiler tables (text) of one training step and one inference call, after `warmup`
    untimed ones; `compile`: model.compile (the inference table then shows inductor's kernels)."""
    dev = _device(device)
    torch.manual_seed(0)
    if compile:  # each of inductor's C++ kernels as its own row of the table
        import torch._inductor.config as inductor_config

        inductor_config.cpp.enable_kernel_profile = True
    model = TrajectoryModule(variant, compile=compile, net=net).to(dev)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    batch = bundled_batch(dataset, batch_size).to(dev)
    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if dev.type == "cuda" else [])

    def train() -> None:
        train_step(model, optimizer, batch, precision, dev)

    def infer() -> None:
        with torch.no_grad(), autocast(precision, dev):
            model(batch)

    tables = {}
    for name, work, mode in (("train_step", train, True), ("inference", infer, False)):
        model.train(mode)
        for _ in range(warmup):
            work()
        with profile(activities=activities) as prof:
            work()
        tables[name] = _table(prof, rows, dev.type == "cuda")
    return tables
