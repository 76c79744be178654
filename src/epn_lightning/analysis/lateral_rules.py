"""How far does the lateral velocity at t carry? Rules without learning, on one split.

For each time constant tau of `net.lateral_decay_s` (models/baselines.py `damped_lateral`: the
least-squares lateral velocity of the last `net.residual_fit_steps` points, decaying as
exp(-h / tau)), the lateral RMSE at the last step, overall and on lane-change samples
(`lat_label != 0`), and over all steps. tau = 0 is lane keeping (the lateral position held);
constant velocity (the last step, kept for the whole horizon) is the last row.

    python -m epn_lightning.analysis.lateral_rules --data highd_interaction --split train
"""

import argparse
from collections.abc import Sequence

import torch
from torch import Tensor

from epn_lightning.analysis.plan_sensitivity import load_dataset, rmse
from epn_lightning.conf_path import group_options
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models.priors import damped_lateral, least_squares_step
from epn_lightning.models.variants import NetConfig

DEFAULT_TAUS_S: tuple[float, ...] = (0.0, 0.4, 0.8, 1.2, 1.6, 2.0, 3.0, 5.0)


def lateral_displacements(
    dataset: TrajectoryDataset, limit: int | None, batch_size: int = 4096
) -> tuple[Tensor, Tensor, Tensor]:
    """The first `limit` samples' history (S, T_h, 2), future lateral displacement from x_t (S, T_f)
    and lane-change flag (S,)."""
    n = len(dataset) if limit is None else min(limit, len(dataset))
    hists, futs, changes = [], [], []
    for start in range(0, n, batch_size):
        batch = dataset.__getitems__(list(range(start, min(start + batch_size, n))))
        hists.append(batch.hist)
        futs.append(batch.fut[..., 0] - batch.hist[:, -1:, 0])
        changes.append(batch.lat_label != 0)
    return torch.cat(hists), torch.cat(futs), torch.cat(changes)


def rule_table(
    hist: Tensor,
    fut_lat: Tensor,
    lane_change: Tensor,
    taus_s: Sequence[float],
    rate_hz: float,
    fit_steps: int,
) -> list[dict[str, float | str]]:
    """One row per rule: name, RMSE at the last step (all, lane changes), RMSE over all steps."""
    steps = fut_lat.shape[1]
    step_x = least_squares_step(hist, min(fit_steps, hist.shape[1]))[:, 0]  # (S,) m per step
    preds: list[tuple[str, Tensor]] = [
        (
            f"tau = {tau:g} s" + (" (lane keeping)" if tau == 0 else ""),
            damped_lateral(step_x, steps, tau * rate_hz),
        )
        for tau in taus_s
    ]
    cv = constant_velocity(hist, steps)[..., 0] - hist[:, -1:, 0]  # (S, T_f)
    preds.append(("constant velocity (last step)", cv))
    rows: list[dict[str, float | str]] = []
    changes = lane_change.numpy()
    for name, pred in preds:
        err = (fut_lat - pred).numpy()  # (S, T_f)
        rows.append(
            {
                "rule": name,
                "last": rmse(err[:, -1]),
                "last_lane_change": rmse(err[changes, -1]),
                "all_steps": rmse(err.ravel()),
            }
        )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--data",
        default="highd_interaction",
        choices=group_options("data"),
        help="data preset (conf/data/<data>.yaml)",
    )
    parser.add_argument("--split", default="train", choices=("train", "val", "test"))
    parser.add_argument("--limit", type=int, default=None, help="first N samples of the split")
    parser.add_argument(
        "--taus", type=float, nargs="+", default=list(DEFAULT_TAUS_S), help="time constants in s (>= 0)"
    )
    args = parser.parse_args(argv)
    if any(tau < 0 for tau in args.taus):
        parser.error(f"--taus: expected time constants >= 0, found {min(args.taus)}")
    if args.limit is not None and args.limit < 1:
        parser.error(f"--limit: expected a positive number of samples, found {args.limit}")
    dataset = load_dataset(args.data, args.split)
    hist, fut, changes = lateral_displacements(dataset, args.limit)
    rate = dataset.sample_rate_hz
    rows = rule_table(hist, fut, changes, args.taus, rate, NetConfig().residual_fit_steps)
    counts = f"{hist.shape[0]} samples, {int(changes.sum())} lane changes"
    print(f"{args.data}/{args.split}: lateral RMSE (m) of rules, {counts}\n")
    print(f"| rule | at {fut.shape[1] / rate:g} s | at {fut.shape[1] / rate:g} s, lane changes | all steps |")
    print("| --- | --- | --- | --- |")
    for row in rows:
        print(
            f"| {row['rule']} | {row['last']:.3f} | {row['last_lane_change']:.3f} | {row['all_steps']:.3f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
