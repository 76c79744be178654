"""Test-split evaluation of a trained model and the files it writes (metrics, tables, figures)."""

import json
import logging
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch

from epn_lightning.atomic import atomic_write_text
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.relations import FOLLOWER
from epn_lightning.plans import apply_plan
from epn_lightning.report.breakdown import breakdown_table
from epn_lightning.report.figures import PredictionExample, plot_predictions, plot_rmse_over_horizon
from epn_lightning.report.metrics_json import build_metrics_json, write_metrics_json
from epn_lightning.report.tables import ade_fde_table, rmse_table

log = logging.getLogger(__name__)

LATERAL_EXAMPLES: dict[int, str] = {1: "left lane change", 0: "lane keep", 2: "right lane change"}
"""lat_label -> panel title, in the order of the paper's Fig. 3."""


FOLLOWER_EXAMPLE = "follower"
"""Key of the follower example (drawn under the recorded and the braking plan) in find_examples."""


def find_examples(loader: Any, max_batches: int = 200) -> dict[int | str, tuple[TrajectoryBatch, int]]:
    """First test sample of each lateral manoeuvre (lat_label -> (its batch, index in it)) and
    of a follower (FOLLOWER_EXAMPLE -> ...)."""
    found: dict[int | str, tuple[TrajectoryBatch, int]] = {}
    wanted: dict[int | str, Any] = {
        label: lambda b, label=label: b.lat_label == label for label in LATERAL_EXAMPLES
    }
    wanted[FOLLOWER_EXAMPLE] = lambda b: b.relation == FOLLOWER
    for batch_number, batch in enumerate(loader):
        for key, select in wanted.items():
            if key in found:
                continue
            hits = torch.nonzero(select(batch)).flatten()
            if hits.numel():
                found[key] = (batch, int(hits[0]))
        if len(found) == len(wanted) or batch_number + 1 >= max_batches:
            break
    return found


def _predict(model: pl.LightningModule, one: TrajectoryBatch) -> np.ndarray:
    pred, _ = model(one)  # (1, K, T, 2) or (1, T, 2)
    return (pred if pred.dim() == 4 else pred.unsqueeze(1))[0].cpu().numpy()  # (K, T, 2)


@torch.no_grad()
def prediction_examples(model: pl.LightningModule, loader: Any) -> list[PredictionExample]:
    """Predict the k trajectories of one left-change, keep and right-change test sample, and of
    one follower under the recorded and (dotted) the braking plan, with the same latent samples."""
    model.eval()
    examples: list[PredictionExample] = []
    found = find_examples(loader)
    rate = float(model.hparams.sample_rate_hz)
    for key, title in [*LATERAL_EXAMPLES.items(), (FOLLOWER_EXAMPLE, "follower: recorded and braking plan")]:
        if key not in found:
            continue
        batch, index = found[key]
        one = batch.select(torch.tensor([index])).to(model.device)
        alt = {}
        if key == FOLLOWER_EXAMPLE:
            braked = apply_plan(one, "brake", rate)
            with torch.random.fork_rng(
                devices=[model.device.index or 0] if model.device.type == "cuda" else []
            ):
                alt = {"alt_preds": _predict(model, braked), "alt_plan": braked.plan[0].cpu().numpy()}
        examples.append(
            PredictionExample(
                title=title,
                hist=one.hist[0].cpu().numpy(),
                plan=one.plan[0].cpu().numpy(),
                fut=one.fut[0].cpu().numpy(),
                preds=_predict(model, one),
                ego_hist=one.ego_hist[0].cpu().numpy(),
                rate_hz=rate,
                **alt,
            )
        )
    return examples


def write_report_files(payload: dict[str, Any], out_dir: Path, label: str) -> list[Path]:
    """metrics.json, rmse.md/csv (Tables 1-2 layout), ade_fde.md/csv (Table 3), breakdown.md/csv
    (when the payload has a breakdown), RMSE figure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_metrics_json(out_dir / "metrics.json", payload)
    written = [out_dir / "metrics.json"]
    tables = {"rmse": rmse_table(payload), "ade_fde": ade_fde_table(payload)}
    if "breakdown" in payload:
        tables["breakdown"] = breakdown_table(payload)
    for stem, (markdown, csv) in tables.items():
        atomic_write_text(out_dir / f"{stem}.md", markdown)
        atomic_write_text(out_dir / f"{stem}.csv", csv)
        written += [out_dir / f"{stem}.md", out_dir / f"{stem}.csv"]
    horizons = [float(key.rstrip("s")) for key in payload["rmse"]]
    plot_rmse_over_horizon(
        out_dir / "rmse_over_horizon.png", {label: list(payload["rmse"].values())}, horizons
    )
    written.append(out_dir / "rmse_over_horizon.png")
    return written


def evaluate_on_test(
    trainer: pl.Trainer,
    model: pl.LightningModule,
    datamodule: pl.LightningDataModule,
    out_dir: Path,
    dataset: str,
    ckpt_path: str | None = None,
    plan: str = "recorded",
    provenance: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the test split under the ego plan `plan` (plans.py), write every output file, log
    figures to wandb; returns metrics.json (with `provenance`'s entries, e.g. `trained_on` /
    `evaluated_on`, added)."""
    model.set_eval_plan(plan)
    # verbose=False: the breakdown adds hundreds of values; the tables written below hold them all.
    extra_path = out_dir / ".test_extra_values.json"  # the breakdown, written by the test pass
    extra_path.unlink(missing_ok=True)
    model.extra_values_path = extra_path
    results = trainer.test(model, datamodule=datamodule, ckpt_path=ckpt_path, verbose=False)
    values = {key: float(value) for key, value in results[0].items()}
    if trainer.is_global_zero and extra_path.exists():  # also from ddp_spawn workers
        values.update(json.loads(extra_path.read_text()))
        extra_path.unlink()
    payload = build_metrics_json(
        values,
        protocol=model.protocol,
        k=model.num_modes,
        rule=getattr(model.hparams, "selection", None) if model.protocol == "best_of_k" else None,
        model=model.variant,
        dataset=dataset,
        plan=plan,
    )
    payload.update(provenance or {})
    if not trainer.is_global_zero:
        return payload
    write_report_files(payload, out_dir, model.label)
    figure = out_dir / "predictions.png"
    examples = prediction_examples(model, datamodule.test_dataloader())
    if examples:
        plot_predictions(figure, examples)
    log_to_wandb(trainer, payload, [p for p in (figure, out_dir / "rmse_over_horizon.png") if p.exists()])
    log.info("test RMSE (m): %s; metrics written to %s", payload["rmse"], out_dir)
    return payload


def summary_values(payload: dict[str, Any]) -> dict[str, Any]:
    """metrics.json flattened for a wandb summary: test/rmse_5s, ..., test/protocol."""
    flat: dict[str, Any] = {f"test/{key}": payload[key] for key in ("protocol", "k", "miss_rate", "samples")}
    for quantity in ("rmse", "ade", "fde"):
        flat.update({f"test/{quantity}_{h}": value for h, value in payload[quantity].items()})
    for key in ("breakdown", "plan", "plan_shift"):
        if key in payload:
            flat.update(_flatten_nested(payload[key], f"test/{key}"))
    return flat


def _flatten_nested(value: Any, prefix: str) -> dict[str, Any]:
    """{"a": {"b": 1}} -> {"<prefix>/a/b": 1}."""
    if not isinstance(value, dict):
        return {prefix: value}
    flat: dict[str, Any] = {}
    for key, inner in value.items():
        flat.update(_flatten_nested(inner, f"{prefix}/{key}"))
    return flat


def log_to_wandb(trainer: pl.Trainer, payload: dict[str, Any], figures: list[Path]) -> None:
    """Prediction figures as wandb images and the test metrics as the run summary (rank zero)."""
    from lightning.pytorch.loggers import WandbLogger

    for logger in trainer.loggers:
        if isinstance(logger, WandbLogger):
            logger.experiment.summary.update(summary_values(payload))
            if figures:
                captions = [p.stem for p in figures]
                logger.log_image(key="test/figures", images=[str(p) for p in figures], caption=captions)
