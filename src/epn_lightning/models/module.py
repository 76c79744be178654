"""TrajectoryModule: one LightningModule for EPN, its ablation variants and the baselines.

It composes two parts and does the Lightning plumbing (losses, metric updates and logging,
optimiser):

- the encoder (models/encoder.py), in its plan-independent part (`encoder.encode_targets`:
  histories, neighbour branch) and its plan-dependent part (`encode_plan`: plan encoder, plan
  branch, in `net.plan_frame`, fused by `net.plan_fusion`);
- the head (models/heads.py): EndpointHead (EPN family), ManeuverHead (PCS-LSTM family) or
  RuleHead (baselines without parameters), each with `loss` and `predict`. Which one, with
  which settings, is the variant's `head` in conf/model/<variant>.yaml.

- `val/loss` / `test/loss` are the training objective on that data (posterior z, true manoeuvre);
  the metrics use inference (prior samples, all manoeuvres).
- Device transfer: Lightning's default `transfer_batch_to_device` calls `TrajectoryBatch.to`
  (any object with a `to` method is moved that way), so no override is needed.
- The baselines have no parameters and predict in metres: `automatic_optimization` is off and
  `configure_optimizers` returns None, so `trainer.fit` only logs its loss and `trainer.test`
  evaluates it directly; `has_trainable_parameters` lets a training script skip `fit`.
- Checkpoints written before the heads were modules keep loading: their `cvae.`, `correction.`,
  `decoder.` and `maneuver.` weights are moved under `head.` on load.
"""

import inspect
import json
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from lightning import LightningModule
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import Tensor

from epn_lightning import units
from epn_lightning.atomic import atomic_write_text
from epn_lightning.conf_path import yaml_defaults
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.errors import ConfigValueError
from epn_lightning.metrics.breakdown import breakdown_groups
from epn_lightning.metrics.displacement import horizon_key, trajectory_metrics
from epn_lightning.metrics.plan_shift import PlanShift
from epn_lightning.models import heads as head_classes
from epn_lightning.models.baselines import PLAN_PRIORS, BaselineConfig, newell_delay_steps, residual_prior
from epn_lightning.models.encoder import FeatureFusionEncoder, TargetContext
from epn_lightning.models.heads import LEGACY_STATE_PREFIXES, HeadInputs, HeadSettings, TrajectoryHead
from epn_lightning.models.plan_gain import PlanGain, ego_deviation
from epn_lightning.models.scaling import scale_batch
from epn_lightning.models.variants import VARIANTS, NetConfig, VariantSpec, spec_from_config, with_switches
from epn_lightning.plans import REACTION_GATE_M, apply_plan, causal_plan, check_plan

_MODEL = yaml_defaults("model/_base.yaml")
"""The model settings' defaults: conf/model/_base.yaml (the one place they are written)."""
_PRE = yaml_defaults("data/_base.yaml", "preprocess")

SHAPE_HPARAMS: tuple[str, ...] = ("history_steps", "future_steps", "sample_rate_hz", "grid_rows", "grid_cols")
"""Data-shape settings stored in every checkpoint; `check_compatible` compares them."""


def _plain(value: Any) -> Any:
    """OmegaConf containers -> plain dicts / lists (for hparams and dataclass construction)."""
    if isinstance(value, DictConfig | ListConfig):
        return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def variant_spec(variant: str, given: Mapping[str, Any], switches: Mapping[str, Any] | None) -> VariantSpec:
    """The spec of a model: the variant's conf/model file (VARIANTS), with the spec keys the
    config or checkpoint gives (label, row, inputs, head, protocol) on top, then the legacy
    `switches`. A variant outside conf/model/ must give inputs, head and protocol itself."""
    values = {key: value for key, value in given.items() if value is not None}
    if variant in VARIANTS:
        values = {**VARIANTS[variant].as_config(), **values}
    elif not {"inputs", "head", "protocol"} <= set(values):
        raise ValueError(
            f"unknown model variant {variant!r}; expected one of {sorted(VARIANTS)}, "
            "or a model config that sets inputs, head and protocol"
        )
    return with_switches(spec_from_config(variant, values), switches)


def head_class(spec: VariantSpec) -> type[TrajectoryHead]:
    """The models/heads.py class the spec's head._target_ names (nothing else is imported)."""
    cls = getattr(head_classes, spec.head_class, None)
    if not (isinstance(cls, type) and issubclass(cls, TrajectoryHead)):
        raise ValueError(f"model.head._target_: {spec.head_class!r} is not a head of models/heads.py")
    return cls


def check_head_arguments(spec: VariantSpec) -> None:
    """Refuse head settings the head class does not take or of the wrong type (ConfigValueError
    naming `model.head.<key>`): e.g. `correction: "no"`, which would otherwise count as true."""
    cls = head_class(spec)
    parameters = inspect.signature(cls.__init__).parameters
    hints = typing.get_type_hints(cls.__init__)
    for key, value in spec.head_config.items():
        if key == "_target_":
            continue
        if key not in parameters or key in ("self", "settings"):
            known = [name for name in parameters if name not in ("self", "settings")]
            raise ConfigValueError(f"model.head.{key}", f"a setting of {cls.__name__} ({known})", key)
        wanted = hints.get(key)
        if wanted in (bool, int, float, str) and not _is_plain(value, wanted):
            raise ConfigValueError(f"model.head.{key}", f"a {wanted.__name__}", value)


def _is_plain(value: Any, wanted: type) -> bool:
    """Whether a config value is of a plain type: a bool is no number, an int is a float."""
    if isinstance(value, bool):
        return wanted is bool
    return isinstance(value, wanted) or (wanted is float and isinstance(value, int))


def _move_legacy_head_keys(module: Any, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
    """load_state_dict pre-hook: old checkpoints' head weights (`cvae.*`, ...) -> `head.*`."""
    for key in list(state_dict):
        local = key[len(prefix) :]
        if key.startswith(prefix) and local.startswith(LEGACY_STATE_PREFIXES):
            state_dict[f"{prefix}head.{local}"] = state_dict.pop(key)


def check_model_settings(values: Mapping[str, Any]) -> None:
    """Refuse model settings that cannot work (ConfigValueError naming `model.<key>`); `values`
    holds some of k, sigma_t, selection, kl_free_bits, mean_endpoint_weight, prior_loss_weight, lr,
    loss_axis_weights."""
    rules: dict[str, tuple[Any, str]] = {
        "k": (lambda v: v >= 1, "an integer >= 1 (endpoint samples)"),
        "sigma_t": (lambda v: v >= 0, "a latent std >= 0"),
        "selection": (lambda v: v in ("ade", "fde"), "'ade' or 'fde' (the best-of-k rule)"),
        "kl_free_bits": (lambda v: v >= 0, "a floor in nats >= 0"),
        "mean_endpoint_weight": (lambda v: v >= 0, "a loss weight >= 0"),
        "prior_loss_weight": (lambda v: v >= 0, "a loss weight >= 0"),
        "lr": (lambda v: v >= 0, "a learning rate >= 0"),
        "loss_axis_weights": (
            lambda v: len(v) == 2 and min(v) > 0,
            "two positive numbers (lateral, longitudinal)",
        ),
    }
    for key, (ok, expected) in rules.items():
        if key in values and not ok(values[key]):
            raise ConfigValueError(f"model.{key}", expected, values[key])


def check_prior_inputs(
    spec: VariantSpec,
    cv_residual: bool,
    residual_prior: str,
    newell_delay_s: float,
    history_steps: int,
    sample_rate_hz: float,
) -> None:
    """A variant without the plan input must not see the plan through its trajectory prior, and
    Newell's delay (the newell prior, the newell_following rule) must fall inside the history."""
    reads_plan = cv_residual and residual_prior in PLAN_PRIORS
    if reads_plan and not spec.use_plan:
        raise ConfigValueError(
            "model.net.residual_prior",
            f"a prior that does not read the ego's plan for {spec.name!r}, whose inputs leave it out",
            residual_prior,
            hint="compare against lane_keeping, the same rule without the plan",
        )
    uses_newell = reads_plan or spec.head_config.get("rule") == "newell_following"
    if uses_newell and newell_delay_steps(newell_delay_s, sample_rate_hz) >= history_steps:
        raise ConfigValueError(
            "model.net.newell_delay_s",
            f"a delay shorter than the history ({history_steps} steps at {sample_rate_hz:g} Hz)",
            newell_delay_s,
        )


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
        kl_free_bits: float = _MODEL["kl_free_bits"],
        mean_endpoint_weight: float = _MODEL["mean_endpoint_weight"],
        prior_loss_weight: float = _MODEL["prior_loss_weight"],
        loss_axis_weights: tuple[float, float] | list[float] = tuple(_MODEL["loss_axis_weights"]),
        lr: float = _MODEL["lr"],
        selection: str = _MODEL["selection"],
        switches: Mapping[str, Any] | None = None,
        baseline: Mapping[str, Any] | None = None,
    ):
        """`label` .. `protocol`: the variant's spec (default: its conf/model file); `switches`
        optionally overrides use_speed/use_accel/use_plan/correction/protocol (legacy);
        `baseline` sets the no-learning baselines (models/baselines.py BaselineConfig)."""
        super().__init__()
        given = {
            "label": label,
            "row": row,
            "inputs": _plain(inputs),
            "head": _plain(head),
            "protocol": protocol,
        }
        switches = _plain(switches) or {}
        # a plain list in hparams, so checkpoints load with weights_only
        loss_axis_weights = [float(w) for w in _plain(loss_axis_weights)]
        spec = variant_spec(variant, given, switches)
        net_config = NetConfig.from_dict(_plain(net))
        net = net_config.to_dict()
        inputs, head = _plain(inputs), _plain(head)  # plain in hparams (weights_only loading)
        check_model_settings(
            {"k": k, "sigma_t": sigma_t, "selection": selection, "kl_free_bits": kl_free_bits, "lr": lr}
            | {"loss_axis_weights": loss_axis_weights, "mean_endpoint_weight": mean_endpoint_weight}
            | {"prior_loss_weight": prior_loss_weight}
        )
        self.save_hyperparameters()
        self.variant = spec.name
        self.spec = spec
        self.label = spec.label
        self.protocol = spec.protocol
        self.net_config = net_config
        self.lr = lr
        self.cv_prior = (
            residual_prior(
                net_config.residual_prior,
                future_steps,
                net_config.residual_fit_steps,
                newell_delay_steps(net_config.newell_delay_s, sample_rate_hz),
                net_config.lateral_decay_s * sample_rate_hz,
                None  # the prior sees positions / position_scale_m
                if net_config.follower_gate_lateral_m is None
                else net_config.follower_gate_lateral_m / net_config.position_scale_m,
            )
            if net_config.cv_residual
            else None
        )
        check_prior_inputs(
            spec,
            net_config.cv_residual,
            net_config.residual_prior,
            net_config.newell_delay_s,
            history_steps,
            sample_rate_hz,
        )
        check_head_arguments(spec)
        cls = head_class(spec)
        self.encoder = (
            FeatureFusionEncoder(
                grid_rows, grid_cols, net_config, spec.use_speed, spec.use_accel, spec.use_plan
            )
            if cls.needs_encoder
            else None
        )
        self.direct_plan = (
            spec.use_plan and net_config.plan_fusion == "grid_direct" and self.encoder is not None
        )
        enc_size = (
            0
            if self.encoder is None
            else self.encoder.out_features + (net_config.plan_hidden if self.direct_plan else 0)
        )
        self.plan_gain = (
            PlanGain(
                enc_size,
                future_steps,
                newell_delay_steps(net_config.newell_delay_s, sample_rate_hz),
                net_config.plan_hidden,
                net_config.leaky_slope,
            )
            if net_config.plan_gain and spec.use_plan and cls.needs_encoder  # the others ignore it
            else None
        )
        self.prior_loss_weight = float(prior_loss_weight)
        settings = HeadSettings(
            enc_size=enc_size,
            net=net_config,
            future_steps=future_steps,
            sample_rate_hz=sample_rate_hz,
            k=k,
            sigma_t=sigma_t,
            kl_weight=kl_weight,
            recon_weight=recon_weight,
            correction_detach=correction_detach,
            kl_free_bits=kl_free_bits,
            mean_endpoint_weight=float(mean_endpoint_weight),
            loss_axis_weights=(loss_axis_weights[0], loss_axis_weights[1]),
            baseline=BaselineConfig.from_dict(_plain(baseline)),
        )
        own = {key: value for key, value in spec.head_config.items() if key != "_target_"}
        self.head: TrajectoryHead = cls(settings, **own)
        self.trainable = self.has_trainable_parameters
        self.automatic_optimization = self.trainable
        self.register_load_state_dict_pre_hook(_move_legacy_head_keys)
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

    @property
    def num_modes(self) -> int:
        """Trajectories per sample the head predicts (k for the CVAE, 6 manoeuvres, 1 for a rule)."""
        return self.head.num_modes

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
        if not self.head.samples_endpoints and any(value is not None for value in wanted.values()):
            given = ", ".join(name for name, value in wanted.items() if value is not None)
            raise ValueError(f"{given}: only the CVAE (EPN) variants sample endpoints, not {self.variant!r}")
        self.head.set_sampling(k, sigma_t, correction, owner=repr(self.variant))

    # ---- network passes -------------------------------------------------------------------

    def scaled_batch(self, batch: TrajectoryBatch) -> TrajectoryBatch:
        """The batch in the networks' units (models/scaling.py)."""
        net = self.net_config
        return scale_batch(batch, net.position_scale_m, net.speed_scale_mps, net.accel_scale_mps2)

    def head_inputs(self, batch: TrajectoryBatch) -> HeadInputs:
        """What the head reads: the batch in metres and scaled, its trajectory prior and enc."""
        scaled = self.scaled_batch(batch)
        prior = self.trajectory_prior(scaled)  # (B, 1, T, 2)
        enc = None
        if self.encoder is not None:
            enc, prior = self.encode(scaled, prior)  # (B, E), (B, 1, T, 2) with the plan gain
        return HeadInputs(enc=enc, prior=prior, scaled=scaled, batch=batch)

    def forward(self, batch: TrajectoryBatch) -> tuple[Tensor, Tensor | None]:
        """Inference: pred (B, K, T_f, 2) in metres and probs (B, K) or None (EPN, the rules)."""
        self._check_batch(batch)
        return self.head.predict(self.head_inputs(batch))

    def plan_input(self, plan: Tensor, prior: Tensor) -> Tensor:
        """The plan as the plan LSTM sees it (B, Tf, 2), by `net.plan_frame`:

        - target (paper): relative to the target at t;
        - ego: relative to the ego at t, i.e. the ego's own displacement. The ego's position at t
          is not in the batch; it is taken as plan[0] - (plan[1] - plan[0]), exact at constant
          velocity and within a * dt^2 (0.12 m at 3 m/s^2, 5 Hz) otherwise. Its offset from the
          target stays in t_plan's cell and in the ego's history in t_nei;
        - residual: relative to the trajectory prior (B, 1, Tf, 2) the decoders add to (the
          target's own extrapolation with cv_residual): for the ego ahead, the gap the target
          would have to it if it kept its velocity, step by step;
        - ego_deviation: the ego's deviation from its own constant velocity, the velocity of the
          plan's first step: plan[h] - plan[0] - h (plan[1] - plan[0]); 0 for an ego that keeps
          its speed and lane.
        """
        frame = self.net_config.plan_frame
        if frame == "target":
            return plan
        if frame == "ego":
            return plan - (2.0 * plan[:, :1] - plan[:, 1:2])
        if frame == "ego_deviation":
            return ego_deviation(plan)
        return plan - prior[:, 0]

    def encode_plan(
        self, context: TargetContext, plan: Tensor, ego_cell: Tensor, prior: Tensor, ego_hist: Tensor
    ) -> tuple[Tensor, Tensor]:
        """(enc (B, E), prior (B, 1, Tf, 2)) of encoded targets under a plan (B, Tf, 2), scaled
        units: the plan as `net.plan_conditioning` lets each target see it (with `causal`, the
        ego's constant-velocity extrapolation from ego_hist (B, Th, 2) for a target that cannot
        react to it, plans.causal_plan); enc with net.plan_frame and net.plan_fusion applied; the
        prior given (`trajectory_prior` under the same plan) plus, with `net.plan_gain`, the
        learned gain on the ego's deviation (models/plan_gain.py), which reads enc."""
        if self.net_config.plan_conditioning == "causal":
            plan = causal_plan(plan, ego_hist, REACTION_GATE_M / self.net_config.position_scale_m)
        plan_in = self.plan_input(plan, prior)  # (B, Tf, 2)
        # (B, E): [t_nei, t_plan branches, enc_dyn]
        enc = self.encoder.encode_plan(context, plan_in, ego_cell)
        if self.direct_plan:
            # plan_fusion = grid_direct: the plan LSTM state (B, plan_hidden) also enters enc, before enc_dyn
            dyn = context.enc_dyn.shape[1]
            enc = torch.cat([enc[:, :-dyn], self.encoder.plan(plan_in), enc[:, -dyn:]], dim=-1)
        if self.plan_gain is not None:
            prior = prior + self.plan_gain(enc, plan)  # (B, 1, Tf, 2)
        return enc, prior

    def encode(self, batch: TrajectoryBatch, prior: Tensor) -> tuple[Tensor, Tensor]:
        """(enc (B, E), prior (B, 1, Tf, 2)) of a scaled batch: the encoder's two parts under the
        batch's plan (see `encode_plan`)."""
        context = self.encoder.encode_targets(batch)
        return self.encode_plan(context, batch.plan, batch.ego_cell, prior, batch.ego_hist)

    @property
    def prior_reads_plan(self) -> bool:
        """Whether the trajectory prior depends on the ego's plan (`net.residual_prior=newell`)."""
        return bool(getattr(self.cv_prior, "reads_plan", False))

    def trajectory_prior(self, batch: TrajectoryBatch, plan: Tensor | None = None) -> Tensor:
        """What decoded trajectories are added to (B, 1, T, 2): with `net.cv_residual` the rule
        `net.residual_prior` names (constant velocity, smoothed velocity, lane keeping, or plan
        following by Newell's model, which reads `plan` (B, T, 2), default batch.plan; decoders then learn the
        deviation from it), else zeros (paper form)."""
        if self.cv_prior is None:
            return batch.fut.new_zeros(batch.batch_size, 1, *batch.fut.shape[1:])
        if self.prior_reads_plan:
            return self.cv_prior(batch, plan)
        return self.cv_prior(batch.hist)

    def compute_loss(self, batch: TrajectoryBatch) -> tuple[Tensor, dict[str, Tensor]]:
        """Training objective of the variant, in scaled units: (total loss, named parts)."""
        self._check_batch(batch)
        inputs = self.head_inputs(batch)
        total, parts = self.head.loss(inputs)
        if self.plan_gain is not None and self.prior_loss_weight:
            # the gained prior is also fitted on its own, so the gain learns what the plan predicts
            # even where the posterior latent would carry the future (models/plan_gain.py)
            parts["prior_mse"] = self.head.axis_mse(inputs.prior[:, 0], inputs.scaled.fut)
            total = total + self.prior_loss_weight * parts["prior_mse"]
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
        if not self.trainable:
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
