"""Does a trained EPN use the ego's plan, and does it learn lateral motion?

For one checkpoint and one split of a data preset it reports, per sample group (all, lane
changes, and each relation of the target to its ego: follower, leader, side, other):

- RMSE at the last horizon (5 s) of the best-of-k trajectory (selected by full 2-D ADE, as the
  project's metrics do), in 2-D and per axis (the components of that selected trajectory);
- the same for two rules: constant velocity (`models/baselines.py`) and hold-lateral (lateral
  position held at its value at t, longitudinal constant velocity);
- the lateral error of the mean over the k modes (does the model know the lateral position
  but lose it in the best-of-k choice, which the longitudinal error decides?);
- the plan sensitivity: the mean over samples of the mean over modes of the longitudinal shift
  of the predicted last-step endpoint when the recorded plan is replaced by the braking plan of
  `plans.py` (`plan=brake`: BRAKE_DECEL_MPS2 from the ego's speed at t to standstill, along its
  recorded path). The same latent samples are drawn under both plans, so the shift is the
  plan's effect only.

The relation is the one every sample carries (`batch.relation`, data/relations.py): follower /
leader = the ego directly ahead of / behind the target in its lane, no vehicle between them;
side = the target in a lane next to the ego's; other = the rest (the same lane with a vehicle
between, or two or more lanes away). Results written before this script read that relation
grouped differently: "side" was any other lane, and "between" looked only at the target's grid
neighbours; compare them with newer ones in the "all" and "lane_change" groups only.

The split is the data preset's datamodule as configured (conf/data/<data>.yaml; its cache under
`paths.cache_dir`); trailing key=value overrides change it, e.g. paths.cache_dir=/scratch/epn.

    python -m epn_lightning.analysis.plan_sensitivity --run /path/to/run --split val
    python -m epn_lightning.analysis.plan_sensitivity --ckpt X.ckpt --data highd_interaction
"""

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from epn_lightning.conf_path import group_options
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.dataset import TrajectoryDataset
from epn_lightning.data.relations import RELATION_NAMES
from epn_lightning.metrics.selection import select_trajectory
from epn_lightning.models.priors import ConstantVelocity
from epn_lightning.plans import apply_plan
from epn_lightning.runs import best_checkpoints, saved_overrides

GROUPS: tuple[str, ...] = ("all", "lane_change", *RELATION_NAMES)


def hold_lateral(hist: Tensor, future_steps: int) -> Tensor:
    """Lateral position held at t, longitudinal constant velocity: hist (B, Th, 2) -> (B, T, 2)."""
    pred = ConstantVelocity(future_steps)(hist)[:, 0].clone()  # (B, T, 2)
    pred[..., 0] = hist[:, -1:, 0]
    return pred


def endpoint_errors(pred: Tensor, fut: Tensor) -> Tensor:
    """Signed last-step error per axis of one trajectory per sample: (B, T, 2), (B, T, 2) -> (B, 2)."""
    return pred[:, -1] - fut[:, -1]


def rmse(errors: np.ndarray) -> float:
    """Root mean square of (N,) errors (of distances or of one axis); nan for N = 0."""
    return float(np.sqrt(np.mean(np.square(errors)))) if errors.size else math.nan


@dataclass
class Collected:
    """Per-sample arrays over a whole split (S samples)."""

    model_err: np.ndarray  # (S, 2) last-step error (lateral, longitudinal) of the selected mode
    cv_err: np.ndarray  # (S, 2) constant velocity
    hold_err: np.ndarray  # (S, 2) hold lateral + constant-velocity longitudinal
    shift: np.ndarray  # (S,) mean over modes of the longitudinal endpoint shift, braking - recorded
    lat_label: np.ndarray  # (S,)
    relation: np.ndarray  # (S,) RELATION_NAMES index (batch.relation)
    mode_mean_lat_err: np.ndarray | None = None  # (S,) lateral error of the mean over the k modes


@torch.no_grad()
def predict_under_plans(
    model: Any, batch: TrajectoryBatch, plans: Sequence[Tensor], seed: int
) -> list[Tensor]:
    """The model's k trajectories (B, K, T, 2) in metres under each plan (B, T, 2) in metres,
    with the same latent samples (the torch seed is reset to `seed` before each plan)."""
    network = model.network
    context = network.encode(batch)
    out = []
    for plan in plans:
        torch.manual_seed(seed)
        out.append(network.predict(context, plan.unsqueeze(0))[0][0])  # (B, K, T, 2)
    return out


@torch.no_grad()
def input_reliance(
    model: Any, batch: TrajectoryBatch, seed: int = 0, perm: Tensor | None = None
) -> dict[str, float]:
    """How much the k predicted endpoints move (mean distance, m) when one part of enc
    (nei: t_nei branch, plan: t_plan branch, dyn: enc_dyn) is swapped between samples (a random
    permutation, or `perm`) with the same latent samples; `spread` is the mean distance of the k
    endpoints from their mean. A conditional model moves by about its error when the part that
    informs it is swapped; one whose latent carries the future by itself hardly moves. The plan
    gain's addition to the prior (`net.plan_gain`) stays that of the unswapped enc: this measures
    what the head reads."""
    scale = model.net_config.position_scale_m
    network = model.network
    context = network.encode(batch)
    inputs = network.condition(context)
    enc, prior = inputs.enc, inputs.prior  # (B, E), (B, 1, T, 2)
    nei, dyn = context.targets.social_nei.shape[1], context.targets.enc_dyn.shape[1]
    parts = {
        "nei": slice(0, nei),
        "plan": slice(nei, enc.shape[1] - dyn),
        "dyn": slice(enc.shape[1] - dyn, None),
    }
    if perm is None:
        perm = torch.randperm(batch.batch_size, generator=torch.Generator().manual_seed(seed))

    def endpoints(e: Tensor) -> Tensor:
        torch.manual_seed(seed)
        return network.head.endpoint_outputs(e, prior=prior)["pred"][:, :, -1] * scale  # (B, K, 2)

    ref = endpoints(enc)
    out = {"spread": float((ref - ref.mean(dim=1, keepdim=True)).norm(dim=-1).mean())}
    for name, part in parts.items():
        swapped = enc.clone()
        swapped[:, part] = enc[perm][:, part]
        out[name] = float((endpoints(swapped) - ref).norm(dim=-1).mean())
    return out


def collect(
    model: Any,
    dataset: TrajectoryDataset,
    rate_hz: float,
    batch_size: int = 512,
    seed: int = 0,
    limit: int | None = None,
) -> Collected:
    """Run the model on `dataset` (first `limit` samples, `rate_hz` samples per second) under the
    recorded plan and under `plans.apply_plan(batch, "brake", rate_hz)`."""
    n = len(dataset) if limit is None else min(limit, len(dataset))
    parts: dict[str, list[np.ndarray]] = {name: [] for name in Collected.__dataclass_fields__}
    model.eval()
    for start in range(0, n, batch_size):
        batch = dataset.__getitems__(list(range(start, min(start + batch_size, n))))
        brake = apply_plan(batch, "brake", rate_hz).plan  # (B, T, 2)
        recorded, braked = predict_under_plans(model, batch, [batch.plan, brake], seed + start)
        chosen = select_trajectory(recorded, batch.fut, protocol="best_of_k", rule="ade")  # (B, T, 2)
        cv = ConstantVelocity(batch.fut.shape[1])(batch.hist)[:, 0]
        parts["model_err"].append(endpoint_errors(chosen, batch.fut).numpy())
        parts["cv_err"].append(endpoint_errors(cv, batch.fut).numpy())
        parts["hold_err"].append(
            endpoint_errors(hold_lateral(batch.hist, batch.fut.shape[1]), batch.fut).numpy()
        )
        parts["shift"].append((braked[:, :, -1, 1] - recorded[:, :, -1, 1]).mean(dim=1).numpy())
        parts["lat_label"].append(batch.lat_label.numpy())
        parts["relation"].append(batch.relation.numpy())
        parts["mode_mean_lat_err"].append((recorded[:, :, -1, 0].mean(dim=1) - batch.fut[:, -1, 0]).numpy())
    return Collected(**{name: np.concatenate(values) for name, values in parts.items()})


def group_masks(c: Collected) -> dict[str, np.ndarray]:
    masks = {"all": np.ones_like(c.lat_label, dtype=bool), "lane_change": c.lat_label != 0}
    masks.update({name: c.relation == i for i, name in enumerate(RELATION_NAMES)})
    return masks


def summarise(c: Collected) -> dict[str, dict[str, float]]:
    """Per group: samples; RMSE (2-D, lateral, longitudinal) of the model, constant velocity and
    hold-lateral at the last step; the mean braking-plan shift (m, negative = back)."""
    out: dict[str, dict[str, float]] = {}
    for name, mask in group_masks(c).items():
        row: dict[str, float] = {"samples": int(mask.sum())}
        for method, err in (("model", c.model_err), ("cv", c.cv_err), ("hold", c.hold_err)):
            e = err[mask]
            row[f"{method}_rmse"] = rmse(np.linalg.norm(e, axis=1))
            row[f"{method}_lat"] = rmse(e[:, 0])
            row[f"{method}_lon"] = rmse(e[:, 1])
        if c.mode_mean_lat_err is not None:
            row["mode_mean_lat"] = rmse(c.mode_mean_lat_err[mask])
        row["brake_shift"] = float(c.shift[mask].mean()) if mask.any() else math.nan
        out[name] = row
    return out


COLUMNS: tuple[tuple[str, str], ...] = (
    ("samples", "samples"),
    ("model_rmse", "model 2-D"),
    ("model_lat", "model lat"),
    ("model_lon", "model lon"),
    ("cv_rmse", "CV 2-D"),
    ("cv_lat", "CV lat"),
    ("cv_lon", "CV lon"),
    ("hold_lat", "hold-lat lat"),
    ("mode_mean_lat", "mode-mean lat"),
    ("brake_shift", "brake shift"),
)


def to_markdown(summary: dict[str, dict[str, float]], title: str) -> str:
    first = next(iter(summary.values()))
    columns = [(k, label) for k, label in COLUMNS if k in first]
    header = "| group | " + " | ".join(label for _, label in columns) + " |"
    lines = [title, "", header, "| --- " * (len(columns) + 1) + "|"]
    for name, row in summary.items():
        cells = [
            f"{int(row[k])}"
            if k == "samples"
            else f"{row[k]:+.2f}"
            if k == "brake_shift"
            else f"{row[k]:.2f}"
            for k, _ in COLUMNS
            if k in row
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def find_checkpoint(run: Path) -> Path:
    """The run's last best-*.ckpt; FileNotFoundError if it has none."""
    best = best_checkpoints(run)
    if not best:
        raise FileNotFoundError(f"no checkpoints/best-*.ckpt under {run}")
    return best[-1]


def run_data_preset(run: Path) -> str:
    """The data preset a run was trained on (its saved `data=` override; highd, the default, if none)."""
    import yaml

    overrides = yaml.safe_load(saved_overrides(run).read_text())
    return next((o.split("=", 1)[1] for o in overrides if o.startswith("data=")), "highd")


def load_dataset(data: str, split: str, overrides: Sequence[str] = ()) -> TrajectoryDataset:
    """The `split` of data preset `data`: its datamodule from conf/data/<data>.yaml with `overrides`
    (the cache under `paths.cache_dir`, as for epn-train)."""
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from epn_lightning.hydra_app import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"data={data}", *overrides])
    datamodule = instantiate(cfg.data)
    datamodule.setup()
    return datamodule.datasets[split]


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments every checkpoint analysis takes: --run or --ckpt, --data, --split, --seed,
    --out and trailing config overrides."""
    parser.add_argument("--run", type=Path, help="run directory (its best checkpoint and data preset)")
    parser.add_argument("--ckpt", type=Path, help="checkpoint (instead of --run)")
    parser.add_argument("--data", choices=group_options("data"), help="data preset (default: the run's)")
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the latent samples")
    parser.add_argument("--out", type=Path, help="write <out>.json and <out>.md")
    parser.add_argument(
        "overrides",
        nargs="*",
        help="key=value config overrides, e.g. data.root=/data/highD paths.cache_dir=/scratch/epn",
    )


def checkpoint_and_data(
    parser: argparse.ArgumentParser, run: Path | None, ckpt: Path | None, data: str | None
) -> tuple[Path, str]:
    """The checkpoint and data preset of `--run` / `--ckpt` / `--data`: the run's best checkpoint
    and training preset unless given; a missing one is the parser's one-line error."""
    if ckpt is None and run is None:
        parser.error("one of --run or --ckpt is needed")
    try:
        path = ckpt or find_checkpoint(run)
    except FileNotFoundError as error:
        parser.error(str(error))
    if data is None:
        if run is None:
            parser.error("--data is needed with --ckpt")
        data = run_data_preset(run)
    if not Path(path).is_file():
        parser.error(f"{path}: expected a checkpoint file, found none")
    return Path(path), data


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_run_arguments(parser)
    parser.add_argument("--limit", type=int, default=None, help="first N samples of the split")
    parser.add_argument("--k", type=int, default=None, help="modes per target (default: the model's k)")
    parser.add_argument(
        "--sigma-t",
        type=float,
        default=None,
        help="latent std at test (default: the model's; 0 = the prior mean)",
    )
    args = parser.parse_args(argv)
    from epn_lightning.checkpoints import load_module

    ckpt, data = checkpoint_and_data(parser, args.run, args.ckpt, args.data)
    model = load_module(Path(ckpt))
    try:
        model.network.head.set_sampling(args.k, args.sigma_t, None, owner=str(ckpt))
    except ValueError as error:
        parser.error(str(error))
    dataset = load_dataset(data, args.split, args.overrides)
    rate_hz = float(model.hparams.sample_rate_hz)
    summary = summarise(collect(model, dataset, rate_hz, seed=args.seed, limit=args.limit))
    title = f"{ckpt} on {data}/{args.split} (RMSE at {model.hparams.future_steps / rate_hz:g} s, m)"
    reliance = input_reliance(model, dataset.__getitems__(list(range(min(2048, len(dataset))))), args.seed)
    text = to_markdown(summary, title) + (
        "\nendpoint movement (m) when a part of enc is swapped between samples (first 2,048): "
        + ", ".join(f"{k} {v:.2f}" for k, v in reliance.items())
        + "\n"
    )
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "checkpoint": str(ckpt),
            "data": data,
            "split": args.split,
            "k": getattr(model.network.head, "k", None),
            "sigma_t": getattr(model.network.head, "sigma_t", None),
            "groups": summary,
            "reliance": reliance,
        }
        args.out.with_suffix(".json").write_text(json.dumps(payload, indent=2))
        args.out.with_suffix(".md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
