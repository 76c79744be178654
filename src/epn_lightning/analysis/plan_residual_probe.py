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

Then the same for the model's own best-of-k (its k and sigma_T, selected by 2-D ADE as the
metrics do): RMSE at the horizon in 2-D of the k trajectories as predicted, and with each
probe's correction added to all k, longitudinally, growing linearly over the horizon. Does a fan
moved by what the plan says get closer than the fan as it is?

    python -m epn_lightning.analysis.plan_residual_probe --run /path/to/run --split test
"""

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from epn_lightning.analysis.linear_probe import probe_features, relation_probes, with_plan
from epn_lightning.analysis.plan_sensitivity import (
    find_checkpoint,
    load_dataset,
    predict_under_plans,
    rmse,
    run_data_preset,
)
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.metrics.selection import select_trajectory


@torch.no_grad()
def predictions(
    model: torch.nn.Module, dataset: TrajectoryDataset, n: int, batch_size: int = 512
) -> tuple[np.ndarray, np.ndarray]:
    """The model's trajectories (n, K, T, 2) in metres under the recorded plan and the true
    futures (n, T, 2), first n samples in order, the same frame."""
    preds, futs = [], []
    model.eval()
    for start in range(0, n, batch_size):
        batch = dataset.__getitems__(list(range(start, min(start + batch_size, n))))
        preds.append(predict_under_plans(model, batch, [batch.plan], seed=start)[0].numpy())  # (B, K, T, 2)
        futs.append(batch.fut.numpy())
    return np.concatenate(preds), np.concatenate(futs)


def first(features: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    return {name: values[:n] for name, values in features.items()}


def shifted_best_of_k(pred: np.ndarray, fut: np.ndarray, shift: np.ndarray) -> float:
    """2-D RMSE at the last step of the best-of-k (2-D ADE) after moving every mode of sample i
    longitudinally by shift[i] * h / T at step h: pred (S, K, T, 2), fut (S, T, 2), shift (S,)."""
    steps = pred.shape[2]
    ramp = np.arange(1, steps + 1) / steps  # (T,)
    moved = pred.copy()
    moved[..., 1] += shift[:, None, None] * ramp[None, None, :]
    chosen = select_trajectory(torch.from_numpy(moved), torch.from_numpy(fut))  # (S, T, 2)
    return rmse(np.linalg.norm(chosen[:, -1].numpy() - fut[:, -1], axis=-1))


def probe_residuals(
    train: dict[str, np.ndarray],
    train_res: np.ndarray,
    other: dict[str, np.ndarray],
    other_res: np.ndarray,
    fan: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, dict[str, float]]:
    """Per relation of `relation_probes`: samples, the model's residual RMS, after the
    histories probe, after the histories + plan probe, and the plan's share (1 - plan / histories).
    With `fan` (the other split's k trajectories and futures): best-of-k 2-D RMSE at the horizon
    as predicted and moved by each probe (`shifted_best_of_k`), and the plan's gain over the
    histories' shift (1 - plan / histories)."""
    out = {}
    for name, mv, hist_coef, plan_coef in relation_probes(train, train_res, other):
        shift_hist = other["hist"][mv] @ hist_coef  # (S_rel,)
        shift_plan = with_plan(other, mv) @ plan_coef  # (S_rel,)
        histories, plan = rmse(other_res[mv] - shift_hist), rmse(other_res[mv] - shift_plan)
        row = {
            "samples": int(mv.sum()),
            "model": rmse(other_res[mv]),
            "histories": histories,
            "with_plan": plan,
            "plan_share": 1.0 - plan / histories if histories > 0 else 0.0,
        }
        if fan is not None:
            pred, fut = fan[0][mv], fan[1][mv]
            row["fan"] = shifted_best_of_k(pred, fut, np.zeros(len(fut)))
            row["fan_histories"] = shifted_best_of_k(pred, fut, shift_hist)
            row["fan_plan"] = shifted_best_of_k(pred, fut, shift_plan)
            row["fan_plan_gain"] = 1.0 - row["fan_plan"] / row["fan_histories"]
        out[name] = row
    return out


def to_markdown(result: dict[str, dict[str, float]], title: str, k: int | None = None) -> str:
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
    if k is not None:
        lines += [
            "",
            f"best-of-{k} 2-D RMSE at the horizon (m), the fan as predicted and moved by each probe",
            "",
            "| relation | samples | as predicted | moved by histories probe | moved by + plan probe "
            "| plan's gain |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for name, r in result.items():
            lines.append(
                f"| {name} | {r['samples']} | {r['fan']:.2f} | {r['fan_histories']:.2f} "
                f"| {r['fan_plan']:.2f} | {100 * r['fan_plan_gain']:.1f} % |"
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
    k, sigma_t = model.network.head.num_modes, getattr(model.network.head, "sigma_t", None)
    data = run_data_preset(args.run)
    datasets = {split: load_dataset(data, split) for split in ("train", args.split)}
    count = {name: len(d) if args.limit is None else min(args.limit, len(d)) for name, d in datasets.items()}
    fan = predictions(model, datasets[args.split], count[args.split])  # k trajectories, as the metrics
    model.network.head.set_sampling(1, 0.0, None, owner=str(ckpt))
    sets = []
    for split, dataset in datasets.items():
        pred, fut = predictions(model, dataset, count[split])  # (n, 1, T, 2): z at the prior's mean
        feats = first(probe_features(dataset, dataset.sample_rate_hz), count[split])
        sets += [feats, fut[:, -1, 1] - pred[:, 0, -1, 1]]
    model.network.head.set_sampling(k, sigma_t, None, owner=str(ckpt))
    result = probe_residuals(*sets, fan=fan)
    title = f"{ckpt} on {data}/{args.split}: longitudinal residual of the k = 1 trajectory at the horizon (m)"
    text = to_markdown(result, title, k)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
        args.out.with_suffix(".md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
