"""Test-split evaluation of a trained model and the files it writes (metrics, tables, figures).

predictions.png shows samples of the test pass itself: FigureExamples, a callback that
`evaluate_on_test` adds to the trainer for its `trainer.test`, picks them as the test loop
shows them to the model; nothing walks the test loader a second time.
"""

import json
import logging
from dataclasses import fields
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch

from epn_lightning.atomic import atomic_write_text
from epn_lightning.checkpoints import read_checkpoint
from epn_lightning.counterfactual_eval import (
    CounterfactualResult,
    counterfactual_manifest,
    evaluate_counterfactual,
)
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.data.relations import FOLLOWER
from epn_lightning.plans import apply_plan
from epn_lightning.report.breakdown import breakdown_table
from epn_lightning.report.counterfactual import counterfactual_table, pairs_csv, ratio_table
from epn_lightning.report.figures import (
    PredictionExample,
    plot_counterfactual_shift,
    plot_predictions,
    plot_rmse_over_horizon,
)
from epn_lightning.report.metrics_json import build_metrics_json, write_metrics_json
from epn_lightning.report.tables import ade_fde_table, rmse_table
from epn_lightning.runs import examples_path, extra_values_path, metrics_path

log = logging.getLogger(__name__)

LATERAL_EXAMPLES: dict[int, str] = {1: "left lane change", 0: "lane keep", 2: "right lane change"}
"""lat_label -> panel title, in the order of the paper's Fig. 3."""


FOLLOWER_EXAMPLE = "follower"
"""Key of the follower example (drawn under the recorded and the braking plan)."""
FOLLOWER_TITLE = "follower: recorded and braking plan"
"""Where the test pass leaves its examples in the run directory (read, then removed, by
evaluate_on_test); a file, since under ddp_spawn they are collected in another process."""


def _predict(model: pl.LightningModule, one: TrajectoryBatch) -> np.ndarray:
    pred, _ = model(one)  # (1, K, T, 2) or (1, T, 2)
    return (pred if pred.dim() == 4 else pred.unsqueeze(1))[0].float().cpu().numpy()  # (K, T, 2)


def _devices(model: pl.LightningModule) -> list[int]:
    return [model.device.index or 0] if model.device.type == "cuda" else []


def prediction_example(model: pl.LightningModule, one: TrajectoryBatch, key: int | str) -> PredictionExample:
    """The panel of the one-sample batch `one`: its k predictions under the recorded plan and,
    for the follower example, also under the braking plan with the same latent samples."""
    rate = float(model.hparams.sample_rate_hz)
    alt = {}
    if key == FOLLOWER_EXAMPLE:
        braked = apply_plan(one, "brake", rate)
        with torch.random.fork_rng(devices=_devices(model)):
            alt = {"alt_preds": _predict(model, braked), "alt_plan": braked.plan[0].cpu().numpy()}
    return PredictionExample(
        title=FOLLOWER_TITLE if key == FOLLOWER_EXAMPLE else LATERAL_EXAMPLES[int(key)],
        hist=one.hist[0].cpu().numpy(),
        plan=one.plan[0].cpu().numpy(),
        fut=one.fut[0].cpu().numpy(),
        preds=_predict(model, one),
        ego_hist=one.ego_hist[0].cpu().numpy(),
        rate_hz=rate,
        **alt,
    )


class FigureExamples(pl.Callback):
    """The samples of predictions.png, picked from the test pass itself: the first left-change,
    lane-keep and right-change sample and the first follower that the test loop shows the
    model (on_test_batch_end), each predicted by one extra forward of that sample (under the
    recorded plan; the follower also under the braking plan, with the same latent samples).

    The extra forwards run inside torch.random.fork_rng: the test pass draws exactly what it
    would without them. Under DDP only global rank 0 collects, from its own shard of the test
    split (so its first samples, not those of one process), and at on_test_end writes them to
    `path` (JSON) if set: under ddp_spawn that is how they leave the worker.
    """

    KEYS: tuple[int | str, ...] = (*LATERAL_EXAMPLES, FOLLOWER_EXAMPLE)
    """The examples, in panel order."""

    def __init__(self, path: Path | None = None) -> None:
        self.path = path
        self.found: dict[int | str, PredictionExample] = {}

    @property
    def examples(self) -> list[PredictionExample]:
        """The examples found, in panel order (Fig. 3's, then the follower)."""
        return [self.found[key] for key in self.KEYS if key in self.found]

    @torch.no_grad()
    def collect(self, model: pl.LightningModule, batch: TrajectoryBatch) -> None:
        """Add the first sample of `batch` of each kind not found yet."""
        if len(self.found) == len(self.KEYS):
            return
        wanted = {label: batch.lat_label == label for label in LATERAL_EXAMPLES}
        wanted[FOLLOWER_EXAMPLE] = batch.relation == FOLLOWER
        training = model.training
        model.eval()
        try:
            with torch.random.fork_rng(devices=_devices(model)):
                for key, hits in wanted.items():
                    if key in self.found:
                        continue
                    index = torch.nonzero(hits).flatten()[:1]
                    if index.numel():
                        self.found[key] = prediction_example(model, batch.select(index), key)
        finally:
            model.train(training)

    def on_test_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self.found = {}

    def on_test_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if trainer.is_global_zero:
            self.collect(pl_module, batch)

    def on_test_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.is_global_zero and self.path is not None:
            write_examples(self.path, self.examples)


class TestPassValues(pl.Callback):
    """The breakdown and plan-shift values of a test pass (synchronised by compute()), as plain
    floats in `values` and, on global rank 0, in the JSON file `path` if set.

    They are not logged: hundreds of logged values make the results a ddp_spawn worker sends
    back larger than the pipe the main process reads only after the worker ends (both then wait
    forever). The file carries them out of spawned workers instead.
    """

    __test__ = False  # a callback, not a test class, though its name starts with Test

    def __init__(self, path: Path | None = None) -> None:
        self.path = path
        self.values: dict[str, float] = {}

    def on_test_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        values = {key: float(value) for key, value in pl_module.test_metrics.breakdown_values().items()}
        if pl_module.plan_shift.update_count:  # the test batches carried a what-if plan
            shifts = pl_module.plan_shift.compute()
            values.update({f"test/plan_shift/{key}": float(value) for key, value in shifts.items()})
        self.values = values
        if self.path is not None and trainer.is_global_zero:
            atomic_write_text(self.path, json.dumps(values))


def write_examples(path: Path, examples: list[PredictionExample]) -> None:
    """The examples as JSON (arrays as nested lists), atomically."""
    plain = []
    for example in examples:
        entry = {f.name: getattr(example, f.name) for f in fields(example)}
        plain.append({k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in entry.items()})
    atomic_write_text(path, json.dumps(plain))


def read_examples(path: Path) -> list[PredictionExample]:
    """The examples write_examples wrote (arrays float32)."""
    scalars = {"title", "alt_label", "rate_hz"}
    examples = []
    for entry in json.loads(path.read_text()):
        arrays = {
            k: np.asarray(v, np.float32) for k, v in entry.items() if k not in scalars and v is not None
        }
        examples.append(PredictionExample(**{**entry, **arrays}))
    return examples


def write_report_files(payload: dict[str, Any], out_dir: Path, label: str) -> list[Path]:
    """metrics.json, rmse.md/csv (Tables 1-2 layout), ade_fde.md/csv (Table 3), breakdown.md/csv
    (when the payload has a breakdown), counterfactual.md/csv (when it has a counterfactual
    block), RMSE figure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_metrics_json(metrics_path(out_dir), payload)
    written = [metrics_path(out_dir)]
    tables = {"rmse": rmse_table(payload), "ade_fde": ade_fde_table(payload)}
    if "breakdown" in payload:
        tables["breakdown"] = breakdown_table(payload)
    if "counterfactual" in payload:
        tables["counterfactual"] = counterfactual_table(payload)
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


def tested_counterfactual(
    trainer: pl.Trainer, model: pl.LightningModule, datamodule: Any, manifest: Any, ckpt_path: str | None
) -> CounterfactualResult:
    """The counterfactual evaluation of the weights the test pass tested (those of `ckpt_path`,
    reloaded: under ddp_spawn the test ran in other processes), on the trainer's device."""
    if ckpt_path is not None:
        model.load_state_dict(read_checkpoint(Path(ckpt_path))["state_dict"])
    device = model.device
    model.to(trainer.strategy.root_device)
    try:
        return evaluate_counterfactual(model, datamodule, manifest, trainer.precision_plugin.forward_context)
    finally:
        model.to(device)


def evaluate_on_test(
    trainer: pl.Trainer,
    model: pl.LightningModule,
    datamodule: pl.LightningDataModule,
    out_dir: Path,
    dataset: str,
    ckpt_path: str | None = None,
    provenance: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the test split (under the datamodule's `test_plan`, plans.py), write every output file (on
    global rank 0; predictions.png from the samples FigureExamples picked in that test pass), log
    figures to wandb; returns metrics.json (with `provenance`'s entries, e.g. `trained_on` /
    `evaluated_on`, added). On a counterfactual root (data/counterfactual.py) rank 0 also runs the
    counterfactual evaluation: metrics.json's `counterfactual`, counterfactual.md/csv,
    counterfactual_pairs.csv and counterfactual_shift.png."""
    manifest = counterfactual_manifest(datamodule)  # a bad manifest is refused before the test pass
    plan = str(getattr(datamodule, "test_plan", "recorded"))  # metrics.json's `plan`
    # verbose=False: the breakdown adds hundreds of values; the tables written below hold them all.
    extra_path = extra_values_path(out_dir)  # the breakdown, written by the test pass
    extra_path.unlink(missing_ok=True)
    examples_file = examples_path(out_dir)  # predictions.png's samples, picked by the test pass
    examples_file.unlink(missing_ok=True)
    pass_callbacks = [FigureExamples(examples_file), TestPassValues(extra_path)]
    trainer.callbacks.extend(pass_callbacks)
    try:
        results = trainer.test(
            model, datamodule=datamodule, ckpt_path=ckpt_path, verbose=False, weights_only=True
        )
    finally:  # the trainer may test again (another plan): these callbacks belong to this pass
        trainer.callbacks = [c for c in trainer.callbacks if not any(c is own for own in pass_callbacks)]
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
    figures = [out_dir / "predictions.png", out_dir / "rmse_over_horizon.png"]
    if manifest is not None:
        counterfactual = tested_counterfactual(trainer, model, datamodule, manifest, ckpt_path)
        payload["counterfactual"] = {"protocol": payload["protocol"], **counterfactual.block}
        figures.append(out_dir / "counterfactual_shift.png")
        out_dir.mkdir(parents=True, exist_ok=True)
        plot_counterfactual_shift(figures[-1], counterfactual.points, counterfactual.block["horizon"])
        atomic_write_text(out_dir / "counterfactual_pairs.csv", pairs_csv(counterfactual.points))
    write_report_files(payload, out_dir, model.label)
    figure = out_dir / "predictions.png"
    examples = read_examples(examples_file) if examples_file.exists() else []
    examples_file.unlink(missing_ok=True)
    if examples:
        plot_predictions(figure, examples)
    log_to_wandb(trainer, payload, [p for p in figures if p.exists()])
    log.info("test metrics (all of them in %s):\n%s", metrics_path(out_dir), metrics_tables(payload))
    return payload


def metrics_tables(payload: dict[str, Any]) -> str:
    """The RMSE and ADE/FDE tables of a metrics.json payload (report/tables.py), and on a
    counterfactual root the shift ratios (report/counterfactual.py): what a test pass logs,
    instead of the payload."""
    tables = rmse_table(payload)[0] + "\n" + ade_fde_table(payload)[0]
    return tables + ("\n" + ratio_table(payload) if "counterfactual" in payload else "")


def summary_values(payload: dict[str, Any]) -> dict[str, Any]:
    """metrics.json flattened for a wandb summary: test/rmse_5s, ..., test/protocol."""
    flat: dict[str, Any] = {f"test/{key}": payload[key] for key in ("protocol", "k", "miss_rate", "samples")}
    for quantity in ("rmse", "ade", "fde"):
        flat.update({f"test/{quantity}_{h}": value for h, value in payload[quantity].items()})
    for key in ("breakdown", "plan", "plan_shift", "counterfactual"):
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
    """Prediction figures as wandb images, one key each (`test/figures/<name>`: the figures differ
    in size, and one panel shows a list of images at the first one's size), and the test metrics
    as the run summary (rank zero)."""
    from lightning.pytorch.loggers import WandbLogger

    for logger in trainer.loggers:
        if isinstance(logger, WandbLogger):
            logger.experiment.summary.update(summary_values(payload))
            if figures:
                import wandb

                logger.log_metrics(
                    {f"test/figures/{p.stem}": wandb.Image(str(p), caption=p.stem) for p in figures}
                )
