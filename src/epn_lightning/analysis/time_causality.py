"""Is a model's answer causal in time? The temporal-independence test of Tang, Zhan and Tomizuka
(IROS 2022, "interventional behavior prediction"), on one split of a data preset.

A target cannot react to what the ego does after step h before step h + d, d its reaction
delay. So two plans that agree up to step h and differ after it must give the same prediction
at every step up to h + d. For each h this script keeps the recorded plan up to step h and
then brakes the ego (`brake_after`: BRAKE_DECEL_MPS2 from its planned speed at step h to
standstill, along its planned path), predicts under both plans with the same latent draws and
reports, over the targets:

- `before`: the largest displacement (m) of any mode's position at steps 1 .. h + d, the part a
  time-causal model leaves unchanged (0 for one);
- `violating`: the share of targets whose `before` exceeds 1 cm;
- `after`: the mean over modes of the longitudinal shift of the last step (m), the reaction it
  is allowed (negative = back).

With the paper's conditioning every target reads the whole plan through one LSTM state, and
under causal conditioning every target that can react does, so neither is time-causal (the
script says by how much); the `newell_following` rule is, with d its delay.

    python -m epn_lightning.analysis.time_causality --run /path/to/run --split test
    python -m epn_lightning.analysis.time_causality --ckpt X.ckpt --data highd_interaction --delay-s 1
"""

import argparse
import json
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from epn_lightning.analysis.plan_sensitivity import (
    add_run_arguments,
    checkpoint_and_data,
    load_dataset,
    predict_under_plans,
)
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.plans import braking_plan

MOVED_M = 0.01
"""A target whose prediction before h + d moves by more than this (m) violates the test."""


def brake_after(plan: Tensor, ego_hist: Tensor, steps_kept: int, rate_hz: float) -> Tensor:
    """plan (B, Tf, 2) kept for its first `steps_kept` steps (h >= 1), then the ego braking from
    its planned speed at step h to standstill along the rest of the planned path (B, Tf, 2)."""
    tf = plan.shape[1]
    if not 1 <= steps_kept < tf:
        raise ValueError(f"steps kept must be in 1 .. {tf - 1}, got {steps_kept}")
    path = torch.cat([ego_hist[:, -1:], plan], dim=1)  # (B, Tf + 1, 2): t, then steps 1 .. Tf
    kept = path[:, : steps_kept + 1]  # (B, h + 1, 2)
    speed = (kept[:, -1] - kept[:, -2]).norm(dim=-1) * rate_hz  # (B,) planned speed at step h
    tail = braking_plan(kept, plan[:, steps_kept:], speed, rate_hz)  # (B, Tf - h, 2)
    return torch.cat([plan[:, :steps_kept], tail], dim=1)


def dependence(
    model: Any, batch: TrajectoryBatch, steps_kept: int, delay_steps: int, rate_hz: float, seed: int
) -> dict[str, Tensor]:
    """Per target (B,): `before` (m), the largest move of a mode's position at steps
    1 .. h + d, and `after`, the mean over modes of the last step's longitudinal shift, when the
    plan brakes after step h (`brake_after`) instead of following the batch's plan."""
    changed = brake_after(batch.plan, batch.ego_hist, steps_kept, rate_hz)
    recorded, braked = predict_under_plans(model, batch, [batch.plan, changed], seed)  # (B, K, Tf, 2)
    shift = braked - recorded  # (B, K, Tf, 2)
    limit = min(steps_kept + delay_steps, batch.plan.shape[1])
    moved = shift[:, :, :limit].norm(dim=-1)  # (B, K, h + d)
    return {"before": moved.flatten(1).amax(dim=1), "after": shift[:, :, -1, 1].mean(dim=1)}  # (B,) each


def summarise(
    model: Any,
    batches: Sequence[TrajectoryBatch],
    kept_s: Sequence[float],
    delay_s: float,
    rate_hz: float,
    seed: int = 0,
) -> dict[str, dict[str, float]]:
    """One row per h (seconds kept, whole steps at rate_hz): targets, mean and largest `before`,
    the share over MOVED_M, and the mean `after`."""
    delay_steps = round(delay_s * rate_hz)
    rows: dict[str, dict[str, float]] = {}
    for seconds in kept_s:
        steps = round(seconds * rate_hz)
        parts = [dependence(model, batch, steps, delay_steps, rate_hz, seed) for batch in batches]
        before = torch.cat([p["before"] for p in parts])  # (S,)
        after = torch.cat([p["after"] for p in parts])  # (S,)
        rows[f"{steps / rate_hz:g}"] = {
            "targets": float(before.numel()),
            "before_mean_m": float(before.mean()),
            "before_max_m": float(before.max()),
            "violating": float((before > MOVED_M).double().mean()),
            "after_mean_m": float(after.mean()),
        }
    return rows


def to_markdown(rows: dict[str, dict[str, float]], title: str) -> str:
    lines = [
        title,
        "",
        "| plan kept (s) | targets | before: mean (m) | before: largest (m) | share moved > 1 cm "
        "| after: mean shift (m) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for kept, row in rows.items():
        lines.append(
            f"| {kept} | {int(row['targets'])} | {row['before_mean_m']:.3f} | {row['before_max_m']:.3f} "
            f"| {row['violating']:.0%} | {row['after_mean_m']:+.2f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_run_arguments(parser)
    parser.add_argument("--limit", type=int, default=2048, help="first N samples of the split (default 2048)")
    parser.add_argument("--delay-s", type=float, default=0.0, help="reaction delay d in seconds (default 0)")
    parser.add_argument(
        "--kept-s",
        type=float,
        nargs="+",
        default=[1.0, 2.0, 3.0, 4.0],
        help="how long the plan is kept before it brakes, seconds (default 1 2 3 4)",
    )
    args = parser.parse_args(argv)
    from epn_lightning.checkpoints import load_module

    ckpt, data = checkpoint_and_data(parser, args.run, args.ckpt, args.data)
    model = load_module(ckpt).eval()
    rate_hz = float(model.hparams.sample_rate_hz)
    horizon_s = int(model.hparams.future_steps) / rate_hz
    bad = [s for s in args.kept_s if not 1 <= round(s * rate_hz) < int(model.hparams.future_steps)]
    if bad:
        parser.error(f"--kept-s must be within one step and {horizon_s:g} s, found {bad}")
    dataset = load_dataset(data, args.split, args.overrides)
    count = min(args.limit, len(dataset))
    batches = [dataset.__getitems__(list(range(i, min(i + 256, count)))) for i in range(0, count, 256)]
    rows = summarise(model, batches, args.kept_s, args.delay_s, rate_hz, args.seed)
    title = (
        f"{ckpt} on {data}/{args.split}, first {count} samples: the plan kept, then braking; "
        f"reaction delay {args.delay_s:g} s"
    )
    text = to_markdown(rows, title)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        payload = {"checkpoint": str(ckpt), "data": data, "split": args.split, "delay_s": args.delay_s}
        args.out.with_suffix(".json").write_text(json.dumps({**payload, "rows": rows}, indent=2))
        args.out.with_suffix(".md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
