"""Is the ego's plan informative in the data at all? A linear least-squares probe (no network).

Target y: the target's longitudinal deviation from its constant speed over the horizon,
y(t + T) - y(t) - v(t) * T. Features per sample, from the dataset arrays:

- histories: the target's and the ego's speed at t, t - 1 s, t - 2 s, their accelerations at t,
  and the gap y_ego - y_target at t (all of which EPN also sees, through t_nei and enc_dyn);
- plus the plan: the ego's own deviation from its constant speed at the horizon and at its
  middle (what only the plan tells).

Fitted per relation (follower / leader / side, data/relations.py) on the train split,
evaluated on another split: RMS of y, residual RMS with histories only and with the plan too, and
the probe's mean shift of y under the braking plan (plans.braking_plan).

    python -m epn_lightning.analysis.linear_probe --data highd_interaction --split test
"""

import argparse
from collections.abc import Iterator, Sequence

import numpy as np
import torch

from epn_lightning.analysis.plan_sensitivity import load_dataset, rmse
from epn_lightning.conf_path import group_options
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.plans import braking_plan


def speed_deviation(start_y: np.ndarray, end_y: np.ndarray, speed: np.ndarray, seconds: float) -> np.ndarray:
    """Longitudinal deviation from constant speed: end - start - speed * seconds, (S,) each."""
    return end_y - start_y - speed * seconds


def probe_features(dataset: TrajectoryDataset, rate_hz: float = 5.0) -> dict[str, np.ndarray]:
    """relation (S,), y (S,), histories (S, 10), plan (S, 2) and braking plan (S, 2) features."""
    a, ids = dataset.arrays, dataset.sample_ids
    steps = dataset.future_steps
    mid = steps // 2
    horizon, half = steps / rate_hz, mid / rate_hz
    tgt = a["smp_target"][ids].astype(np.int64)
    ego = a["smp_ego"][ids].astype(np.int64)
    pos, sp, ac = a["row_pos"], a["row_speed"], a["row_accel"]
    one, two = round(rate_hz), round(2 * rate_hz)
    hist = np.stack(
        [
            sp[tgt],
            ac[tgt],
            sp[tgt - one],
            sp[tgt - two],
            sp[ego],
            ac[ego],
            sp[ego - one],
            sp[ego - two],
            pos[ego, 1] - pos[tgt, 1],
            np.ones(ids.shape[0]),
        ],
        axis=1,
    )  # (S, 10)
    start = pos[ego]  # (S, 2)
    path = pos[ego[:, None] + np.arange(1, steps + 1)]  # (S, T, 2)
    brake = braking_plan(
        torch.from_numpy(start).unsqueeze(1), torch.from_numpy(path), torch.from_numpy(sp[ego]), rate_hz
    ).numpy()  # (S, T, 2)

    def plan_feats(p: np.ndarray) -> np.ndarray:
        return np.stack(
            [
                speed_deviation(start[:, 1], p[:, -1, 1], sp[ego], horizon),
                speed_deviation(start[:, 1], p[:, mid - 1, 1], sp[ego], half),
            ],
            axis=1,
        )  # (S, 2)

    return {
        "relation": a["smp_relation"][ids],
        "y": speed_deviation(pos[tgt, 1], pos[tgt + steps, 1], sp[tgt], horizon),
        "hist": hist,
        "plan": plan_feats(path),
        "brake": plan_feats(brake),
    }


MIN_TRAIN_SAMPLES = 20
"""A relation with fewer training samples gets no probe."""


def fit(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares coefficients (F,) of y (S,) on x (S, F)."""
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return coef


def with_plan(features: dict[str, np.ndarray], mask: np.ndarray, plan_key: str = "plan") -> np.ndarray:
    """The histories and plan features (`plan_key`: plan or brake) of the masked samples, (S', 12)."""
    return np.concatenate([features["hist"][mask], features[plan_key][mask]], axis=1)


def relation_probes(
    train: dict[str, np.ndarray], train_y: np.ndarray, other: dict[str, np.ndarray]
) -> Iterator[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """Per relation (follower, leader, side) with >= MIN_TRAIN_SAMPLES training samples and any in
    `other`: its name, its mask over `other`, and the least-squares coefficients of train_y on
    the histories features and on the histories and plan features, fitted on train."""
    for index, name in enumerate(RELATION_NAMES[:3]):
        mt, mv = train["relation"] == index, other["relation"] == index
        if mt.sum() < MIN_TRAIN_SAMPLES or mv.sum() == 0:
            continue
        yield name, mv, fit(train["hist"][mt], train_y[mt]), fit(with_plan(train, mt), train_y[mt])


def fit_and_evaluate(
    train: dict[str, np.ndarray], other: dict[str, np.ndarray]
) -> dict[str, dict[str, float]]:
    out = {}
    for name, mv, c0, c1 in relation_probes(train, train["y"], other):
        yv = other["y"][mv]
        full_v, braked = with_plan(other, mv), with_plan(other, mv, "brake")
        out[name] = {
            "samples": int(mv.sum()),
            "rms": rmse(yv),
            "histories": rmse(yv - other["hist"][mv] @ c0),
            "with_plan": rmse(yv - full_v @ c1),
            "brake_shift": float(np.mean(braked @ c1 - full_v @ c1)),
        }
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="highd_interaction", choices=group_options("data"))
    parser.add_argument("--split", default="val", choices=("val", "test"))
    args = parser.parse_args(argv)
    result = fit_and_evaluate(
        probe_features(load_dataset(args.data, "train")), probe_features(load_dataset(args.data, args.split))
    )
    print(f"{args.data}, fitted on train, evaluated on {args.split}:")
    print("longitudinal deviation from constant speed at the horizon (m)\n")
    print("| relation | samples | RMS | residual, histories | residual, + plan | braking-plan shift |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, r in result.items():
        cells = [
            f"{r['rms']:.2f}",
            f"{r['histories']:.2f}",
            f"{r['with_plan']:.2f}",
            f"{r['brake_shift']:+.2f}",
        ]
        print(f"| {name} | {r['samples']} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
