"""TrajectoryModule: one LightningModule for EPN, its ablation variants and the baselines.

The variant name (models/variants.py) picks the switches; this module composes the plain
nn.Modules (encoder, CVAE, correction, decoders, baseline) and does the Lightning plumbing:
losses, metric updates and logging, optimiser.

- EPN family: training decodes one trajectory from the posterior endpoint (z = mu + sigma*eps
  given the true endpoint G); the decoder's gradient flows back into G_hat (E_end(G_hat) is an
  ordinary input, not detached). Evaluation draws k latent samples z ~ N(0, sigma_T^2 I),
  vectorised as B*k rows. Loss = MSE(Y, Y_hat) + MSE(G, G_hat) + kl_weight * KL, MSE averaged
  over all coordinates, KL summed over latent dims and averaged over the batch. With the
  correction stage, + recon_weight * MSE(G, G_bar): the CVAE's own reconstruction term (PECNet's),
  which without correction is MSE(G, G_hat) itself; unsupervised, G_bar drifts and the correction
  pulls the k endpoints together (less diverse than EPN (R)'s). `correction_detach` (default)
  stops the gradient from the correction's input E_end(G_bar) into the CVAE (the offset still
  trains D_end and E_end; G_hat = G_bar + offset still passes the decoder's gradient to G_bar):
  through that input the trajectory and endpoint losses made the trained CVAE less diverse.
- Issue 15 switches (all off by default): `kl_free_bits` (KL term sum_d max(KL_d, floor)),
  `loss_axis_weights` (lateral / longitudinal factors in every MSE term), and in `net`:
  `residual_prior` (what cv_residual adds to), `plan_frame` (the plan LSTM's input origin,
  `plan_input`) and `plan_fusion` (the plan LSTM state also straight into enc, `encode_plan`).
- PCS-LSTM family: teacher forcing with the true manoeuvre, loss = MSE + CE(lat) + CE(lon);
  evaluation returns all 6 manoeuvre trajectories with probs p_lat * p_lon.
- `val/loss` / `test/loss` are the training objective on that data (posterior z, true manoeuvre);
  the metrics use inference (prior samples, all manoeuvres).
- Device transfer: Lightning's default `transfer_batch_to_device` calls `TrajectoryBatch.to`
  (any object with a `to` method is moved that way), so no override is needed.
- The baselines (constant velocity, lane keeping, plan following) have no parameters and
  predict in metres (models/baselines.py): `automatic_optimization` is off and
  `configure_optimizers` returns None, so `trainer.fit` only logs its loss and `trainer.test`
  evaluates it directly; `has_trainable_parameters` lets a training script skip `fit`.
"""

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from lightning import LightningModule
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import Tensor

from epn_lightning import units
from epn_lightning.atomic import atomic_write_text
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.metrics.breakdown import breakdown_groups
from epn_lightning.metrics.displacement import horizon_key, trajectory_metrics
from epn_lightning.metrics.plan_shift import PlanShift
from epn_lightning.models.baselines import BASELINE_HEADS, BaselineConfig, build_baseline, residual_prior
from epn_lightning.models.correction import EndpointCorrection
from epn_lightning.models.cvae import EndpointCVAE, kl_free_bits, kl_to_standard_normal
from epn_lightning.models.decoders import ManeuverDecoder, TrajectoryDecoder
from epn_lightning.models.encoder import FeatureFusionEncoder, TargetContext
from epn_lightning.models.scaling import scale_batch
from epn_lightning.models.variants import NetConfig, get_variant
from epn_lightning.plans import apply_plan, check_plan

SHAPE_HPARAMS: tuple[str, ...] = ("history_steps", "future_steps", "sample_rate_hz", "grid_rows", "grid_cols")
"""Data-shape settings stored in every checkpoint; `check_compatible` compares them."""


def _plain(value: Any) -> Any:
    """OmegaConf containers -> plain dicts / lists (for hparams and dataclass construction)."""
    if isinstance(value, DictConfig | ListConfig):
        return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


class TrajectoryModule(LightningModule):
    def __init__(
        self,
        variant: str,
        history_steps: int = 15,
        future_steps: int = 25,
        sample_rate_hz: float = units.SAMPLE_RATE_HZ,
        grid_rows: int = 25,
        grid_cols: int = 5,
        net: Mapping[str, Any] | None = None,
        k: int = 6,
        sigma_t: float = 1.3,
        kl_weight: float = 0.01,
        recon_weight: float = 1.0,
        correction_detach: bool = True,
        kl_free_bits: float = 0.0,
        loss_axis_weights: tuple[float, float] | list[float] = (1.0, 1.0),
        lr: float = 1e-3,
        selection: str = "ade",
        switches: Mapping[str, Any] | None = None,
        baseline: Mapping[str, Any] | None = None,
    ):
        """`switches` optionally overrides the variant's use_speed/use_accel/use_plan/correction/protocol;
        `baseline` sets the no-learning baselines (models/baselines.py BaselineConfig)."""
        super().__init__()
        switches = _plain(switches) or {}
        # a plain list in hparams, so checkpoints load with weights_only
        loss_axis_weights = [float(w) for w in _plain(loss_axis_weights)]
        spec = get_variant(variant, switches)
        net_config = NetConfig.from_dict(_plain(net))
        net = net_config.to_dict()
        if selection not in ("ade", "fde"):
            raise ValueError(f"selection must be 'ade' or 'fde', got {selection!r}")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        self.save_hyperparameters()
        self.variant = spec.name
        self.spec = spec
        self.label = spec.label
        self.protocol = spec.protocol
        self.net_config = net_config
        self.k = k
        self.sigma_t = sigma_t
        self.kl_weight = kl_weight
        self.recon_weight = recon_weight
        self.correction_detach = correction_detach
        if kl_free_bits < 0:
            raise ValueError(f"kl_free_bits must be >= 0, got {kl_free_bits}")
        self.kl_free_bits = float(kl_free_bits)
        weights = loss_axis_weights
        if len(weights) != 2 or min(weights) <= 0:
            raise ValueError(
                f"loss_axis_weights must be two positive numbers (lateral, longitudinal), got {weights}"
            )
        self.register_buffer("axis_weights", torch.tensor(weights), persistent=False)
        self.lr = lr
        self._build(spec, net_config)
        metric_protocol = "most_likely" if spec.protocol == "most_likely" else "best_of_k"
        horizons = [h for h in units.HORIZONS_S if units.horizon_step(h, sample_rate_hz) < future_steps]
        metric_args = {"protocol": metric_protocol, "rule": selection, "horizons_s": horizons}
        self.val_metrics = trajectory_metrics(rate_hz=sample_rate_hz, prefix="val/", **metric_args)
        self.test_metrics = trajectory_metrics(
            rate_hz=sample_rate_hz, prefix="test/", breakdown=True, **metric_args
        )
        self.eval_plan = "recorded"  # set_eval_plan: the ego plan the test pass shows the model
        self.extra_values_path: Path | None = None  # where on_test_epoch_end writes the breakdown
        self.plan_shift = PlanShift(
            units.horizon_step(horizons[-1], sample_rate_hz), horizon_key(horizons[-1])
        )

    def _build(self, spec: Any, net: NetConfig) -> None:
        hp = self.hparams
        self.encoder = self.cvae = self.correction = self.decoder = self.maneuver = self.baseline = None
        self.correction_on = spec.correction  # set_sampling(correction=False) switches it off
        self.cv_prior = None
        self.direct_plan = False  # net.plan_fusion = grid_direct (EPN family with a plan)
        if spec.head in BASELINE_HEADS:
            config = BaselineConfig.from_dict(_plain(hp.baseline))
            self.baseline = build_baseline(spec.head, hp.future_steps, hp.sample_rate_hz, config)
            self.automatic_optimization = False
            self.num_modes = 1
            return
        if net.cv_residual:
            self.cv_prior = residual_prior(net.residual_prior, hp.future_steps, net.residual_fit_steps)
        self.encoder = FeatureFusionEncoder(
            hp.grid_rows, hp.grid_cols, net, spec.use_speed, spec.use_accel, spec.use_plan
        )
        self.direct_plan = spec.use_plan and net.plan_fusion == "grid_direct"
        enc_size = self.encoder.out_features + (net.plan_hidden if self.direct_plan else 0)
        if spec.head == "endpoint":
            self.cvae = EndpointCVAE(
                enc_size,
                net.end_hidden,
                net.end_feature,
                net.latent_dim,
                net.latent_hidden,
                net.dlatent_hidden,
            )
            if spec.correction:
                self.correction = EndpointCorrection(enc_size, net.end_feature, net.dend_hidden)
            self.decoder = TrajectoryDecoder(enc_size + net.end_feature, net.decoder_hidden, hp.future_steps)
            self.num_modes = self.k
        elif spec.head == "maneuver":
            self.maneuver = ManeuverDecoder(
                enc_size, net.decoder_hidden, hp.future_steps, net.lateral_classes, net.longitudinal_classes
            )
            self.num_modes = self.maneuver.num_modes
        else:
            raise ValueError(f"unknown head {spec.head!r}")

    @property
    def applies_correction(self) -> bool:
        """Whether G_hat = G_bar + offset: the variant has the stage and it is switched on."""
        return self.correction is not None and self.correction_on

    @property
    def has_trainable_parameters(self) -> bool:
        return any(p.requires_grad for p in self.parameters())

    def check_compatible(self, **data_shape: Any) -> None:
        """Raise ValueError if any given data-shape setting (SHAPE_HPARAMS) differs from the checkpoint's."""
        unknown = sorted(set(data_shape) - set(SHAPE_HPARAMS))
        if unknown:
            raise ValueError(f"unknown data-shape settings {unknown}; known: {list(SHAPE_HPARAMS)}")
        diff = {
            key: (self.hparams[key], value) for key, value in data_shape.items() if self.hparams[key] != value
        }
        if diff:
            detail = ", ".join(f"{key}: model {m!r} vs data {d!r}" for key, (m, d) in diff.items())
            raise ValueError(f"model variant {self.variant!r} was built for other data ({detail})")

    def _check_batch(self, batch: TrajectoryBatch) -> None:
        th, tf = self.hparams.history_steps, self.hparams.future_steps
        if batch.hist.shape[1] != th or batch.fut.shape[1] != tf or batch.plan.shape[1] != tf:
            raise ValueError(
                f"batch has history {batch.hist.shape[1]}, future {batch.fut.shape[1]}, plan "
                f"{batch.plan.shape[1]} steps; model {self.variant!r} expects {th} / {tf} / {tf}"
            )

    def set_sampling(
        self, k: int | None = None, sigma_t: float | None = None, correction: bool | None = None
    ) -> None:
        """Change how a trained CVAE variant samples at evaluation: k endpoint samples, their
        latent std sigma_T, or `correction=False` to skip the correction stage (its weights stay,
        `correction=True` applies it again). None keeps the trained setting; a setting the variant
        does not have is a ValueError."""
        wanted = {"k": k, "sigma_t": sigma_t, "correction": correction}
        if self.cvae is None and any(value is not None for value in wanted.values()):
            given = ", ".join(name for name, value in wanted.items() if value is not None)
            raise ValueError(f"{given}: only the CVAE (EPN) variants sample endpoints, not {self.variant!r}")
        if k is not None:
            if k < 1:
                raise ValueError(f"k must be >= 1, got {k}")
            self.k = self.num_modes = int(k)
        if sigma_t is not None:
            if sigma_t < 0:
                raise ValueError(f"sigma_t must be >= 0, got {sigma_t}")
            self.sigma_t = float(sigma_t)
        if correction is True and self.correction is None:
            raise ValueError(f"correction=true: {self.variant!r} has no correction stage")
        if correction is not None:
            self.correction_on = bool(correction)

    # ---- network passes -------------------------------------------------------------------

    def endpoint_outputs(
        self,
        enc: Tensor,
        goal: Tensor | None = None,
        k: int | None = None,
        prior: Tensor | None = None,
        z: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """CVAE endpoints, correction and decoding.

        goal (B, 2) given: one posterior sample (K = 1) plus mu, logvar (B, L); goal None: K = k
        prior samples with std sigma_T, or, when `z` (B, K, L) is given, those latent samples
        (drawn by the caller, e.g. from a seed and shared between several plans).
        Returns z (B, K, L), g_bar and g_hat (B, K, 2), pred (B, K, T, 2).
        `prior` (B, 1, T, 2), if given, is the trajectory the decoder's output is added to
        (net.cv_residual). The CVAE, the correction and E_end then all work on endpoints measured
        from the prior's last point, so they see the deviation from constant velocity (O(1 m))
        rather than an absolute endpoint (O(100 m)) whose informative part is a small difference.
        """
        out: dict[str, Tensor] = {}
        b = enc.shape[0]
        origin = enc.new_zeros(b, 2) if prior is None else prior[:, 0, -1]  # (B, 2)
        if goal is not None:
            out["mu"], out["logvar"] = self.cvae.posterior(enc, goal - origin)  # (B, L) each
            z = self.cvae.reparameterize(out["mu"], out["logvar"]).unsqueeze(1)  # (B, 1, L)
        elif z is None:
            z = self.cvae.sample_prior(b, k or self.k, self.sigma_t, enc)  # (B, K, L)
        g_bar = self.cvae.decode(enc, z)  # (B, K, 2), from origin
        g_hat = g_bar
        if self.applies_correction:
            g_in = g_bar.detach() if self.correction_detach else g_bar  # (B, K, 2)
            g_hat = g_bar + self.correction(enc, self.cvae.encode_endpoint(g_in))  # (B, K, 2)
        traj = self.decoder.forward_modes(enc, self.cvae.encode_endpoint(g_hat))  # (B, K, T, 2)
        origin_k = origin.unsqueeze(1)  # (B, 1, 2)
        out.update(
            z=z,
            g_bar=g_bar + origin_k,
            g_hat=g_hat + origin_k,
            pred=traj + (0.0 if prior is None else prior),
        )
        return out

    def scaled_batch(self, batch: TrajectoryBatch) -> TrajectoryBatch:
        """The batch in the networks' units (models/scaling.py)."""
        net = self.net_config
        return scale_batch(batch, net.position_scale_m, net.speed_scale_mps, net.accel_scale_mps2)

    def forward(self, batch: TrajectoryBatch) -> tuple[Tensor, Tensor | None]:
        """Inference: pred (B, K, T_f, 2) in metres and probs (B, K) or None (EPN, constant velocity)."""
        self._check_batch(batch)
        if self.baseline is not None:  # baselines work in metres
            return self.baseline(batch), None
        pred, probs = self._forward_scaled(self.scaled_batch(batch))
        return pred * self.net_config.position_scale_m, probs

    def _forward_scaled(self, batch: TrajectoryBatch) -> tuple[Tensor, Tensor | None]:
        prior = self.trajectory_prior(batch)  # (B, 1, T, 2)
        enc = self.encode(batch, prior)  # (B, E)
        if self.maneuver is not None:
            lat_logits, lon_logits = self.maneuver.classify(enc)
            return self.maneuver.decode_all(enc) + prior, self.maneuver.mode_probs(lat_logits, lon_logits)
        return self.endpoint_outputs(enc, prior=prior)["pred"], None

    def axis_mse(self, pred: Tensor, target: Tensor) -> Tensor:
        """MSE with the (lateral, longitudinal) squared errors multiplied by `loss_axis_weights`
        ((1, 1) is F.mse_loss; (w, 1) leaves the longitudinal-to-KL balance as it is):
        (..., 2), (..., 2) -> ()."""
        return ((pred - target).square() * self.axis_weights).mean()

    def plan_input(self, plan: Tensor, prior: Tensor) -> Tensor:
        """The plan as the plan LSTM sees it (B, Tf, 2), by `net.plan_frame`:

        - target (paper): relative to the target at t;
        - ego: relative to the ego at t, i.e. the ego's own displacement. The ego's position at t
          is not in the batch; it is taken as plan[0] - (plan[1] - plan[0]), exact at constant
          velocity and within a * dt^2 (0.12 m at 3 m/s^2, 5 Hz) otherwise. Its offset from the
          target stays in t_plan's cell and in the ego's history in t_nei;
        - residual: relative to the trajectory prior (B, 1, Tf, 2) the decoders add to (the
          target's own extrapolation with cv_residual): for the ego ahead, the gap the target
          would have to it if it kept its velocity, step by step.
        """
        frame = self.net_config.plan_frame
        if frame == "target":
            return plan
        if frame == "ego":
            return plan - (2.0 * plan[:, :1] - plan[:, 1:2])
        return plan - prior[:, 0]

    def encode_plan(self, context: TargetContext, plan: Tensor, ego_cell: Tensor, prior: Tensor) -> Tensor:
        """enc (B, E) of encoded targets under a plan (B, Tf, 2), scaled units, net.plan_frame applied
        (prior (B, 1, Tf, 2): `trajectory_prior` of the batch)."""
        plan = self.plan_input(plan, prior)  # (B, Tf, 2)
        enc = self.encoder.encode_plan(context, plan, ego_cell)  # (B, E): [t_nei, t_plan branches, enc_dyn]
        if not self.direct_plan:
            return enc
        # net.plan_fusion = grid_direct: the plan LSTM state (B, plan_hidden) also enters enc, before enc_dyn
        dyn = context.enc_dyn.shape[1]
        return torch.cat([enc[:, :-dyn], self.encoder.plan(plan), enc[:, -dyn:]], dim=-1)

    def encode(self, batch: TrajectoryBatch, prior: Tensor) -> Tensor:
        """enc (B, E) of a scaled batch: the encoder's two parts, the plan in net.plan_frame."""
        return self.encode_plan(self.encoder.encode_targets(batch), batch.plan, batch.ego_cell, prior)

    def trajectory_prior(self, batch: TrajectoryBatch) -> Tensor:
        """What decoded trajectories are added to (B, 1, T, 2): with `net.cv_residual` the rule
        `net.residual_prior` names (constant velocity, smoothed velocity or lane keeping; decoders
        then learn the deviation from it), else zeros (paper form)."""
        if self.cv_prior is not None:
            return self.cv_prior(batch.hist)
        return batch.fut.new_zeros(batch.batch_size, 1, *batch.fut.shape[1:])

    def compute_loss(self, batch: TrajectoryBatch) -> tuple[Tensor, dict[str, Tensor]]:
        """Training objective of the variant, in scaled units: (total loss, named parts)."""
        self._check_batch(batch)
        if self.baseline is not None:
            scale = self.net_config.position_scale_m
            traj = F.mse_loss(self.baseline(batch)[:, 0] / scale, batch.fut / scale)
            return traj, {"traj_mse": traj}
        batch = self.scaled_batch(batch)
        prior = self.trajectory_prior(batch)  # (B, 1, T, 2)
        enc = self.encode(batch, prior)  # (B, E)
        if self.maneuver is not None:
            lat_logits, lon_logits = self.maneuver.classify(enc)
            pred = self.maneuver.decode(enc, batch.lat_label, batch.lon_label) + prior[:, 0]  # (B, T, 2)
            parts = {
                "traj_mse": F.mse_loss(pred, batch.fut),
                "lat_ce": F.cross_entropy(lat_logits, batch.lat_label),
                "lon_ce": F.cross_entropy(lon_logits, batch.lon_label),
            }
            return parts["traj_mse"] + parts["lat_ce"] + parts["lon_ce"], parts
        goal = batch.fut[:, -1]  # (B, 2) true endpoint G
        out = self.endpoint_outputs(enc, goal, prior=prior)
        parts = {
            "traj_mse": self.axis_mse(out["pred"][:, 0], batch.fut),
            "end_mse": self.axis_mse(out["g_hat"][:, 0], goal),
            "kl": kl_to_standard_normal(out["mu"], out["logvar"]),
        }
        kl_term = parts["kl"]
        if self.kl_free_bits:
            parts["kl_floored"] = kl_term = kl_free_bits(out["mu"], out["logvar"], self.kl_free_bits)
        total = parts["traj_mse"] + parts["end_mse"] + self.kl_weight * kl_term
        if self.applies_correction and self.recon_weight:
            parts["recon_mse"] = self.axis_mse(out["g_bar"][:, 0], goal)
            total = total + self.recon_weight * parts["recon_mse"]
        return total, parts

    # ---- Lightning hooks ------------------------------------------------------------------

    def _log_loss(self, stage: str, batch: TrajectoryBatch) -> Tensor:
        loss, parts = self.compute_loss(batch)
        b = batch.batch_size
        sync = stage != "train"  # val/test losses are averaged over all DDP ranks
        self.log(f"{stage}/loss", loss, batch_size=b, prog_bar=True, sync_dist=sync)
        parts = {f"{stage}/{name}": value for name, value in parts.items()}
        self.log_dict(parts, batch_size=b, sync_dist=sync)
        return loss

    def training_step(self, batch: TrajectoryBatch, batch_idx: int) -> Tensor | None:
        if self.baseline is not None:
            with torch.no_grad():
                self._log_loss("train", batch)
            return None
        return self._log_loss("train", batch)

    def set_eval_plan(self, plan: str) -> None:
        """The ego plan of the test pass (plans.py: recorded, constant_velocity, brake); with
        another than `recorded`, the test also measures `plan_shift` against the recorded plan."""
        self.eval_plan = check_plan(plan)

    def _evaluate(self, stage: str, batch: TrajectoryBatch) -> None:
        recorded = batch
        if stage == "test":
            batch = apply_plan(batch, self.eval_plan, self.hparams.sample_rate_hz)
        self._log_loss(stage, batch)
        reference = None
        if batch is not recorded:  # the same latent samples under the recorded plan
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

    def on_test_epoch_end(self) -> None:
        """The breakdown and plan-shift values (synchronised by compute()) as plain floats in
        `extra_test_values`, and, on global rank 0, in the JSON file `extra_values_path` if set.

        They are not logged: hundreds of logged values make the results a ddp_spawn worker
        sends back larger than the pipe the main process reads only after the worker ends
        (both then wait forever). The file carries them out of spawned workers instead.
        """
        values = {key: float(value) for key, value in self.test_metrics.breakdown_values().items()}
        if self.eval_plan != "recorded":
            shifts = self.plan_shift.compute()
            values.update({f"test/plan_shift/{key}": float(value) for key, value in shifts.items()})
        self.extra_test_values = values
        if self.extra_values_path is not None and self.trainer.is_global_zero:
            atomic_write_text(self.extra_values_path, json.dumps(values))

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
        # fused: one kernel for all parameters instead of a loop of small ops per tensor (the
        # same update rule; on CPU the default is that per-tensor loop)
        return torch.optim.Adam(params, lr=self.lr, fused=True)
