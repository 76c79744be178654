"""torch.compile against eager, in one process, one thread, on a real batch of the bundled
highD-format sample and the what-if scene of `epn-bench whatif`:

    python scripts/compile_side_by_side.py [ROUNDS]

Prints one JSON line per round: the first call (compile included) and the median of later
calls (ms) of
- a training step (forward, loss, backward, Adam) eager; with the decoder recurrence compiled
  (`decoders.compiled_states` under autograd); with the whole loss compiled (`EPNNet.loss`);
- inference at batch 64 and 1, and 16 what-if plans, with model.compile off and on.
The training variants are not options of the model: this script is where they are measured."""

import json
import statistics
import sys
import time
from collections.abc import Callable

import torch

torch.set_num_threads(1)

from epn_lightning.benchmarks.model import bundled_batch  # noqa: E402
from epn_lightning.benchmarks.whatif import candidate_plans, plans_unchecked, synthetic_scene  # noqa: E402
from epn_lightning.models import decoders  # noqa: E402
from epn_lightning.models.module import TrajectoryModule  # noqa: E402
from epn_lightning.predict import Predictor  # noqa: E402


def timed(work: Callable[[], object], calls: int) -> tuple[float, float]:
    """(first call ms, median ms of `calls` later calls)."""
    start = time.perf_counter()
    work()
    first = (time.perf_counter() - start) * 1e3
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        work()
        times.append((time.perf_counter() - start) * 1e3)
    return first, statistics.median(times)


def train_step(module: TrajectoryModule, batch, loss_fn=None) -> Callable[[], None]:
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-3, fused=True)
    network = module.network

    def step() -> None:
        optimizer.zero_grad(set_to_none=True)
        loss, _ = (loss_fn or network.loss)(network.encode(batch))
        loss.backward()
        optimizer.step()

    return step


def round_figures() -> dict[str, float]:
    batch = bundled_batch("highd", 64)
    out: dict[str, float] = {}
    torch.manual_seed(0)
    module = TrajectoryModule("epn").train()
    out["train_eager_first_ms"], out["train_eager_ms"] = timed(train_step(module, batch), 30)
    eager_states = decoders._states
    decoders._states = torch.compile(eager_states, dynamic=True)  # the autograd steps compiled
    try:
        torch.manual_seed(0)
        module = TrajectoryModule("epn").train()
        out["train_decoder_compiled_first_ms"], out["train_decoder_compiled_ms"] = timed(
            train_step(module, batch), 30
        )
    finally:
        decoders._states = eager_states
    torch.manual_seed(0)
    module = TrajectoryModule("epn").train()
    out["train_loss_compiled_first_ms"], out["train_loss_compiled_ms"] = timed(
        train_step(module, batch, torch.compile(module.network.loss)), 30
    )
    scene = synthetic_scene()
    plans = candidate_plans(scene, 16)
    for name, compiled in (("eager", False), ("compiled", True)):
        torch.manual_seed(0)
        module = TrajectoryModule("epn", compile=compiled).eval()
        one = batch.select(torch.arange(1))
        with torch.inference_mode():
            out[f"infer64_{name}_first_ms"], out[f"infer64_{name}_ms"] = timed(lambda m=module: m(batch), 30)
            out[f"infer1_{name}_first_ms"], out[f"infer1_{name}_ms"] = timed(lambda m=module: m(one), 60)
        predictor = Predictor(module)

        def whatif(p: Predictor = predictor) -> None:
            with plans_unchecked():
                p.predict(scene, plans, seed=0)

        out[f"whatif16_{name}_first_ms"], out[f"whatif16_{name}_ms"] = timed(whatif, 30)
    return out


if __name__ == "__main__":
    for _ in range(int(sys.argv[1]) if len(sys.argv) > 1 else 1):
        print(json.dumps({k: round(v, 2) for k, v in round_figures().items()}), flush=True)
