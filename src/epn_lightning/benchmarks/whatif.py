"""`epn-bench whatif`: P candidate plans for one scene, the shared Predictor path against the
naive one (the same P x U samples through the module's ordinary batched forward).

Workload: one synthetic scene of 8 targets with 15 neighbours each, k = 6, P = 1,
16, 64 plans (the ego's plan shifted sideways by up to 2 m). `naive_unshared` gives each
tiled sample its own target id, so the forward cannot share the target encoding between plans
either (what every sample pair costs without the encoder split). Each measurement announces
itself on stderr (`whatif 3/12: ...`), so a long run shows where it is.
"""

import sys
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import pandas as pd
import torch

from epn_lightning.benchmarks.model import _device, _module, _timed, first_call_ms
from epn_lightning.data.config import GridConfig, PreprocessConfig
from epn_lightning.models.net import tile_plans
from epn_lightning.predict import Predictor, Scene
from epn_lightning.testing import synthetic_batch

PLAN_COUNTS: tuple[int, ...] = (1, 16, 64)
PATHS: tuple[str, ...] = ("shared", "shared_bf16", "naive", "naive_unshared")
PLAN_WARNINGS = r"plan '.*' (leaves the road|is outside every target's grid)"
"""The Predictor's warnings about unusual plans: the shifted synthetic plans draw them on purpose."""


@contextmanager
def plans_unchecked() -> Iterator[None]:
    """Silence the Predictor's plan warnings (PLAN_WARNINGS) only."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", PLAN_WARNINGS, UserWarning)
        yield


def announce(step: int, steps: int, text: str, started: float) -> None:
    """One progress line on stderr: `whatif <step>/<steps>: <text> (<elapsed> s so far)`."""
    elapsed = time.perf_counter() - started
    print(f"whatif {step}/{steps}: {text} ({elapsed:.0f} s so far)", file=sys.stderr, flush=True)


def synthetic_scene(targets: int = 8, neighbours: int = 15, seed: int = 0) -> Scene:
    """A Scene around a synthetic batch: every target's origin at (0, 0), so the scene's frame
    is the batch's target-relative one."""
    batch = synthetic_batch(targets, neighbours, grid=GridConfig(), seed=seed)
    return Scene(
        batch=batch,
        origin=torch.zeros(targets, 2, dtype=torch.float64),
        recording="synthetic",
        frame=int(batch.frame[0]),
        ego_id=int(batch.ego_id[0]),
        rate_hz=5.0,
        ego_hist=batch.ego_hist[0].double(),
        ego_speed=float(batch.ego_speed[0]),
        ego_future=batch.plan[0].double(),
        vehicles=pd.DataFrame({"vehicle_id": batch.target_id, "x": 0.0, "y": 0.0, "lane": 1}),
        preprocess=PreprocessConfig(),
    )


def candidate_plans(scene: Scene, count: int) -> torch.Tensor:
    """(P, Tf, 2): the ego's plan moved sideways by -2 .. +2 m."""
    shift = torch.linspace(-2.0, 2.0, count, dtype=torch.float64) if count > 1 else torch.zeros(1)
    plans = scene.ego_future.unsqueeze(0).repeat(count, 1, 1)  # (P, Tf, 2)
    plans[..., 0] += shift.double().view(-1, 1)
    return plans


def run_whatif_benchmark(
    variant: str = "epn",
    device: str | None = None,
    iterations: int = 30,
    warmup: int = 3,
    k: int = 6,
    plan_counts: tuple[int, ...] = PLAN_COUNTS,
    compile: bool = False,
    net: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """p50 / p95 (ms) of the shared and the naive path per plan count, and their ratio, over
    `iterations` timed calls after `warmup` untimed ones; `compile`: model.compile (the first
    shared call of each count, which compiles, is `shared_first_call_ms`)."""
    started = time.perf_counter()
    steps = len(plan_counts) * len(PATHS)
    dev = _device(device)
    torch.manual_seed(0)
    predictor = Predictor(_module(variant, k, dev, GridConfig(), compile, net), dev)
    low = Predictor(predictor.module, dev, precision="bf16-mixed")  # the same weights, bf16 autocast
    scene = synthetic_scene()
    figures: dict[str, Any] = {
        "variant": variant,
        "net": dict(net or {}),
        "device": str(dev),
        "targets": scene.num_targets,
        "k": k,
        "compile": compile,
    }
    for index, count in enumerate(plan_counts):
        plans = candidate_plans(scene, count)
        rel = (plans.unsqueeze(1) - scene.origin.view(1, -1, 1, 2)).float()  # (P, U, Tf, 2)
        tiled = tile_plans(scene.batch, rel).to(dev)
        unshared = replace(tiled, target_id=torch.arange(tiled.batch_size, device=dev))

        def shared(plans: torch.Tensor = plans) -> None:
            with plans_unchecked():
                predictor.predict(scene, plans, seed=0)

        def shared_bf16(plans: torch.Tensor = plans) -> None:
            with plans_unchecked():
                low.predict(scene, plans, seed=0)

        def naive(batch: Any = tiled) -> None:
            with torch.inference_mode():  # as Predictor runs its network
                predictor.module(batch)

        row: dict[str, float] = {"shared_first_call_ms": first_call_ms(shared, dev)}

        def naive_unshared(batch: Any = unshared) -> None:
            naive(batch)

        works = {
            "shared": shared,
            "shared_bf16": shared_bf16,
            "naive": naive,
            "naive_unshared": naive_unshared,
        }
        for offset, name in enumerate(PATHS):
            step = index * len(PATHS) + offset + 1
            announce(step, steps, f"{count} plans, {name}, {warmup} + {iterations} calls", started)
            times = torch.tensor([s * 1e3 for s in _timed(works[name], dev, warmup, iterations)])
            p50, p95 = times.quantile(torch.tensor([0.5, 0.95])).tolist()
            row[f"{name}_p50_ms"], row[f"{name}_p95_ms"] = p50, p95
        with plans_unchecked():
            exact = predictor.predict(scene, plans, seed=0).trajectories
            rounded = low.predict(scene, plans, seed=0).trajectories
        row["bf16_max_abs_diff_m"] = float((exact - rounded).abs().max())  # bf16 against float32
        row["naive_over_shared"] = row["naive_p50_ms"] / row["shared_p50_ms"]
        row["naive_unshared_over_shared"] = row["naive_unshared_p50_ms"] / row["shared_p50_ms"]
        figures[f"plans_{count}"] = row
    return figures
