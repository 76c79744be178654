"""TrajectoryModule: the Lightning wrapper of an `EPNNet` (models/net.py), for EPN, its ablation
variants and the baselines alike.

It holds the network (`self.network`), the optimiser, the steps, the metrics and their logging;
the network holds everything a prediction is (encode once, predict under any plans).

- `val/loss` / `test/loss` are the training objective on that data (posterior z, true manoeuvre);
  the metrics use inference (prior samples, all manoeuvres).
- Device transfer: Lightning's default `transfer_batch_to_device` calls `TrajectoryBatch.to`.
- The baselines have no parameters and predict in metres: `automatic_optimization` is off and
  `configure_optimizers` returns None, so `trainer.fit` only logs their loss.
- Checkpoints written before the network was its own module keep loading: their `encoder.`,
  `head.`, `plan_gain.` (and older `cvae.`, `correction.`, `decoder.`, `maneuver.`) weights are
  moved under `network.` on load (`move_legacy_state`).
"""

from collections.abc import Mapping
from typing import Any

import torch
from lightning import LightningModule
from torch import Tensor

from epn_lightning import units
from epn_lightning.conf_path import yaml_defaults
from epn_lightning.data.batch import TrajectoryBatch, WhatIfBatch
from epn_lightning.metrics.breakdown import breakdown_groups
from epn_lightning.metrics.displacement import horizon_key, trajectory_metrics
from epn_lightning.metrics.plan_shift import PlanShift
from epn_lightning.models.baselines import BaselineConfig
from epn_lightning.models.build import build_network, variant_spec
from epn_lightning.models.decoders import TrajectoryDecoder
from epn_lightning.models.net import EPNNet
from epn_lightning.models.settings import DataShape, HeadSettings, check_model_settings
from epn_lightning.models.variants import NetConfig
from epn_lightning.plain_values import plain

_MODEL = yaml_defaults("model/_base.yaml")
"""The model settings' defaults: conf/model/_base.yaml (the one place they are written)."""
_PRE = yaml_defaults("data/_base.yaml", "preprocess")

LEGACY_STATE_PREFIXES: dict[str, str] = {
    "encoder.": "network.encoder.",
    "head.": "network.head.",
    "plan_gain.": "network.plan.gain.",
    "cvae.": "network.head.cvae.",
    "correction.": "network.head.correction.",
    "decoder.": "network.head.decoder.",
    "maneuver.": "network.head.maneuver.",
}
"""state_dict prefixes of earlier checkpoints -> where those weights are now."""


def move_legacy_state(module: Any, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
    """load_state_dict pre-hook: earlier checkpoints' keys (LEGACY_STATE_PREFIXES) -> today's."""
    for key in list(state_dict):
        local = key[len(prefix) :]
        for old, new in LEGACY_STATE_PREFIXES.items():
            if key.startswith(prefix) and local.startswith(old):
                state_dict[f"{prefix}{new}{local[len(old) :]}"] = state_dict.pop(key)
                break


class TrajectoryModule(LightningModule):
    def __init__(
        self,
        variant: str,
        label: str | None = None,
        row: int | None = None,
        inputs: Mapping[str, bool] | None = None,
        head: Mapping[str, Any] | None = None,
        protocol: str | None = None,
        history_steps: int = _PRE["history_steps"],
        future_steps: int = _PRE["future_steps"],
        sample_rate_hz: float = _PRE["sample_rate_hz"],
        grid_rows: int = _PRE["grid"]["rows"],
        grid_cols: int = _PRE["grid"]["cols"],
        net: Mapping[str, Any] | None = None,
        k: int = _MODEL["k"],
        sigma_t: float = _MODEL["sigma_t"],
        kl_weight: float = _MODEL["kl_weight"],
        recon_weight: float = _MODEL["recon_weight"],
        correction_detach: bool = _MODEL["correction_detach"],
        loss_axis_weights: tuple[float, float] | list[float] = tuple(_MODEL["loss_axis_weights"]),
        lr: float = _MODEL["lr"],
        selection: str = _MODEL["selection"],
        baseline: Mapping[str, Any] | None = None,
        compile: bool = _MODEL["compile"],
    ):
        """`label` .. `protocol`: the variant's spec (default: its conf/model file); `baseline`
        sets the no-learning baselines (models/baselines.py BaselineConfig); `compile`: the
        decoders' recurrence runs compiled at inference (`set_compiled`)."""
        super().__init__()
        # plain containers in hparams, so that checkpoints load with weights_only
        inputs, head, baseline = plain(inputs), plain(head), plain(baseline)
        spec = variant_spec(
            variant, {"label": label, "row": row, "inputs": inputs, "head": head, "protocol": protocol}
        )
        net_config = NetConfig.from_dict({**spec.net, **(plain(net) or {})})  # the variant's file, then `net`
        net = net_config.to_dict()
        loss_axis_weights = [float(w) for w in plain(loss_axis_weights)]  # a plain list in hparams
        rules = {"k": k, "sigma_t": sigma_t, "kl_weight": kl_weight, "recon_weight": recon_weight}
        check_model_settings(
            rules | {"lr": lr, "selection": selection, "loss_axis_weights": loss_axis_weights}
        )
        self.save_hyperparameters()
        self.variant, self.spec, self.label, self.protocol = spec.name, spec, spec.label, spec.protocol
        self.net_config = net_config
        self.lr = lr
        shape = DataShape(history_steps, future_steps, sample_rate_hz, grid_rows, grid_cols)
        settings = HeadSettings(
            net=net_config,
            shape=shape,
            k=k,
            sigma_t=sigma_t,
            kl_weight=kl_weight,
            recon_weight=recon_weight,
            correction_detach=correction_detach,
            loss_axis_weights=(loss_axis_weights[0], loss_axis_weights[1]),
            baseline=BaselineConfig.from_dict(baseline),
        )
        self.network: EPNNet = build_network(spec, settings)
        self.set_compiled(compile)
        self.trainable = any(p.requires_grad for p in self.parameters())
        self.automatic_optimization = self.trainable
        self.register_load_state_dict_pre_hook(move_legacy_state)
        metric_protocol = "most_likely" if spec.protocol == "most_likely" else "best_of_k"
        horizons = [h for h in units.HORIZONS_S if units.horizon_step(h, sample_rate_hz) < future_steps]
        metric_args = {"protocol": metric_protocol, "rule": selection, "horizons_s": horizons}
        self.val_metrics = trajectory_metrics(rate_hz=sample_rate_hz, prefix="val/", **metric_args)
        self.test_metrics = trajectory_metrics(
            rate_hz=sample_rate_hz, prefix="test/", breakdown=True, **metric_args
        )
        self.plan_shift = PlanShift(
            units.horizon_step(horizons[-1], sample_rate_hz), horizon_key(horizons[-1])
        )

    def set_compiled(self, compiled: bool) -> None:
        """model.compile: the decoders' recurrence, without autograd or autocast (validation,
        test, what-if), runs as one torch.compile program, compiled on its first call; training
        steps stay eager (docs/results.md, "Speed and memory")."""
        for decoder in self.network.modules():
            if isinstance(decoder, TrajectoryDecoder):
                decoder.compiled = bool(compiled)

    @property
    def compiled(self) -> bool:
        """Whether model.compile is on (`set_compiled`)."""
        return any(d.compiled for d in self.network.modules() if isinstance(d, TrajectoryDecoder))

    @property
    def num_modes(self) -> int:
        """Trajectories per sample the head predicts (k for the CVAE, 6 manoeuvres, 1 for a rule)."""
        return self.network.head.num_modes

    def set_sampling(
        self, k: int | None = None, sigma_t: float | None = None, correction: bool | None = None
    ) -> None:
        """Change how a trained CVAE variant samples at evaluation: k endpoint samples, their
        latent std sigma_T, or `correction=False` to skip the correction stage (its weights stay,
        `correction=True` applies it again). None keeps the trained setting; a setting the variant
        does not have is a ValueError."""
        wanted = {"k": k, "sigma_t": sigma_t, "correction": correction}
        head = self.network.head
        if not head.samples_endpoints and any(value is not None for value in wanted.values()):
            given = ", ".join(name for name, value in wanted.items() if value is not None)
            raise ValueError(f"{given}: only the CVAE (EPN) variants sample endpoints, not {self.variant!r}")
        head.set_sampling(k, sigma_t, correction, owner=repr(self.variant))

    def forward(self, batch: TrajectoryBatch) -> tuple[Tensor, Tensor | None]:
        """Inference: pred (B, K, T_f, 2) in metres and probs (B, K) or None (EPN, the rules)."""
        return self.network(batch)

    def compute_loss(self, batch: TrajectoryBatch) -> tuple[Tensor, dict[str, Tensor]]:
        """Training objective of the variant, in network units: (total loss, named parts)."""
        return self.network.loss(self.network.encode(batch))

    # ---- Lightning hooks ------------------------------------------------------------------

    def _log_loss(self, stage: str, batch: TrajectoryBatch) -> Tensor:
        loss, parts = self.compute_loss(batch)
        b = batch.batch_size
        sync = stage != "train"  # val/test losses are averaged over all DDP ranks
        self.log(f"{stage}/loss", loss, batch_size=b, prog_bar=True, sync_dist=sync)
        self.log_dict(
            {f"{stage}/{name}": value for name, value in parts.items()}, batch_size=b, sync_dist=sync
        )
        return loss

    def training_step(self, batch: TrajectoryBatch, batch_idx: int) -> Tensor | None:
        if not self.trainable:
            with torch.no_grad():
                self._log_loss("train", batch)
            return None
        return self._log_loss("train", batch)

    def _evaluate(self, stage: str, batch: TrajectoryBatch) -> None:
        """Loss and metrics of a batch; one that shows a what-if plan (a WhatIfBatch: the
        test loader under `plan=...`) also measures `plan_shift` against its recorded plan."""
        self._log_loss(stage, batch)
        reference = None
        if isinstance(batch, WhatIfBatch):  # the same latent samples under the recorded plan
            recorded = batch.recorded()
            cuda = [self.device.index or 0] if self.device.type == "cuda" else []
            with torch.random.fork_rng(devices=cuda):
                reference, _ = self(recorded)
        pred, probs = self(batch)
        if reference is not None:
            self.plan_shift.update(pred, reference, batch.relation)
        metrics = self.val_metrics if stage == "val" else self.test_metrics
        groups = breakdown_groups(batch.lat_label, batch.lon_label, batch.relation)  # (B, G)
        metrics.update(pred, batch.fut, probs, groups=groups)
        self.log_dict(metrics.loggable(), batch_size=batch.batch_size)

    def on_validation_epoch_start(self) -> None:
        self.val_metrics.reset()

    def on_test_epoch_start(self) -> None:
        # ddp_spawn pickles the module into shared memory, so every rank's metric states start
        # as the SAME tensors; reset() gives each process its own before any update.
        self.test_metrics.reset()
        self.plan_shift.reset()

    def validation_step(self, batch: TrajectoryBatch, batch_idx: int) -> None:
        self._evaluate("val", batch)

    def test_step(self, batch: TrajectoryBatch, batch_idx: int) -> None:
        self._evaluate("test", batch)

    def predict_step(self, batch: TrajectoryBatch, batch_idx: int, dataloader_idx: int = 0) -> dict[str, Any]:
        pred, probs = self(batch)
        return {
            "pred": pred,  # (B, K, T_f, 2)
            "probs": probs,  # (B, K) or None
            "recording": batch.recording,
            "target_id": batch.target_id,
            "ego_id": batch.ego_id,
            "frame": batch.frame,
        }

    def configure_optimizers(self) -> torch.optim.Optimizer | None:
        params = [p for p in self.parameters() if p.requires_grad]
        if not params:
            return None
        # fused: one kernel for all parameters instead of a loop of small ops per tensor
        return torch.optim.Adam(params, lr=self.lr, fused=True)
