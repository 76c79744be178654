"""Does the ego's plan explain what a trained model gets wrong? A linear probe of its residual.

For one run, the model's single mean trajectory (k = 1, sigma_T = 0: z at the prior's mean) is
predicted on the train split and on another split. Its residual is the true longitudinal
position at the horizon minus the predicted one. Per relation (follower / leader / side), a
linear least-squares probe of that residual is fitted on train, from the features of
`linear_probe.probe_features`: the histories (which the model sees too), then the histories and
the plan (the ego's own deviation from its constant speed at the horizon and its middle).

On the other split it reports the model's residual RMS, what remains after each probe, and the
share the plan removes beyond the histories. For a model without the plan that share is a
lower bound on what the plan could add (a linear read of two numbers); for a model with the
plan, what it leaves unused. Near 0: the plan tells nothing the model does not know already.

    python -m epn_lightning.analysis.plan_residual_probe --run /path/to/run --split test
"""

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from epn_lightning.analysis.linear_probe import probe_features
from epn_lightning.analysis.plan_sensitivity import (
    RELATIONS,
    find_checkpoint,
    load_dataset,
    predict_under_plans,
    run_data_preset,
)
from epn_lightning.data.dataset import TrajectoryDataset


@torch.no_grad()
def mean_trajectory_residual(
    model: torch.nn.Module, dataset: TrajectoryDataset, n: int, batch_size: int = 512
) -> np.ndarray:
    """(n,) true minus predicted longitudinal endpoint (m) of the model's k = 1 trajectory on the
    first n samples, in sample order."""
    out = []
    model.eval()
    for start in range(0, n, batch_size):
        batch = dataset.__getitems__(list(range(start, min(start + batch_size, n))))
        pred = predict_under_plans(model, batch, [batch.plan], seed=start)[0]  # (B, 1, T, 2)
        out.append((batch.fut[:, -1, 1] - pred[:, 0, -1, 1]).numpy())
    return np.concatenate(out)


def first(features: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    return {name: values[:n] for name, values in features.items()}


def residual_rms(y: np.ndarray, x_fit: np.ndarray, y_fit: np.ndarray, x: np.ndarray) -> float:
    """RMS of y - x @ c, c the least-squares fit of y_fit on x_fit."""
    coef, *_ = np.linalg.lstsq(x_fit, y_fit, rcond=None)
    return float(np.sqrt(np.mean((y - x @ coef) ** 2)))


def probe_residuals(
    train: dict[str, np.ndarray], train_res: np.ndarray, other: dict[str, np.ndarray], other_res: np.ndarray
) -> dict[str, dict[str, float]]:
    """Per relation with >= 20 training samples: samples, the model's residual RMS, after the
    histories probe, after the histories + plan probe, and the plan's share (1 - plan / histories)."""
    out = {}
    for index, name in enumerate(RELATIONS[:3]):
        mt, mv = train["relation"] == index, other["relation"] == index
        if mt.sum() < 20 or mv.sum() == 0:
            continue
        with_plan_t = np.concatenate([train["hist"][mt], train["plan"][mt]], axis=1)
        with_plan_v = np.concatenate([other["hist"][mv], other["plan"][mv]], axis=1)
        histories = residual_rms(other_res[mv], train["hist"][mt], train_res[mt], other["hist"][mv])
        plan = residual_rms(other_res[mv], with_plan_t, train_res[mt], with_plan_v)
        out[name] = {
            "samples": int(mv.sum()),
            "model": float(np.sqrt(np.mean(other_res[mv] ** 2))),
            "histories": histories,
            "with_plan": plan,
            "plan_share": 1.0 - plan / histories if histories > 0 else 0.0,
        }
    return out


def to_markdown(result: dict[str, dict[str, float]], title: str) -> str:
    lines = [
        title,
        "",
        "| relation | samples | model (k = 1) | after histories probe | after + plan probe | plan's share |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in result.items():
        lines.append(
            f"| {name} | {r['samples']} | {r['model']:.2f} | {r['histories']:.2f} | {r['with_plan']:.2f} "
            f"| {100 * r['plan_share']:.1f} % |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="a run directory (checkpoints/best-*.ckpt)")
    parser.add_argument("--split", default="val", choices=("val", "test"))
    parser.add_argument("--limit", type=int, help="only the first N samples of each split")
    parser.add_argument("--out", type=Path, help="write <out>.json and <out>.md")
    args = parser.parse_args(argv)
    if args.limit is not None and args.limit < 1:
        parser.error(f"--limit: expected an integer >= 1, found {args.limit}")
    from epn_lightning.checkpoints import load_module

    try:
        ckpt = find_checkpoint(args.run)
    except FileNotFoundError as error:
        parser.error(str(error))
    model = load_module(ckpt)
    model.head.set_sampling(1, 0.0, None, owner=str(ckpt))
    data = run_data_preset(args.run)
    sets = {}
    for split in ("train", args.split):
        dataset = load_dataset(data, split)
        n = len(dataset) if args.limit is None else min(args.limit, len(dataset))
        sets[split] = (
            first(probe_features(dataset, dataset.sample_rate_hz), n),
            mean_trajectory_residual(model, dataset, n),
        )
    result = probe_residuals(*sets["train"], *sets[args.split])
    text = to_markdown(result, f"{ckpt} on {data}/{args.split}: longitudinal residual at the horizon (m)")
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
        args.out.with_suffix(".md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
