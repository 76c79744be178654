"""`EPNNet`: one model, one API from training to what-if.

Every variant (EPN and its ablations, PCS-LSTM / CS-LSTM, the rules) is an `EPNNet` composed of
configured parts: a trajectory prior (models/priors.py), the feature-fusion encoder
(models/encoder.py), the plan's path (models/plan/path.py) and a head (models/heads.py). Every
caller goes down the same two steps:

- `encode(batch) -> Context`: everything that does not depend on the plan, once per target row
  (the batch in network units, the encoded histories and neighbours, the plan-free prior);
- `predict(context, plans, z) -> (pred, probs)` under P plans at once, or `loss(context)` under
  the batch's own plan. Training is the case of one plan (the recorded one).

`TrajectoryModule` (Lightning), `Predictor` (what-if), `epn-export` and the analyses call these.
"""

from dataclasses import dataclass, replace

import torch
from torch import Tensor, nn

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.models.encoder import FeatureFusionEncoder, TargetContext
from epn_lightning.models.heads import HeadInputs, TrajectoryHead
from epn_lightning.models.plan.causal import causal_plan
from epn_lightning.models.plan.newell import newell_delay_steps
from epn_lightning.models.plan.path import PlanPath
from epn_lightning.models.priors import residual_prior
from epn_lightning.models.scaling import scale_batch
from epn_lightning.models.settings import HeadSettings
from epn_lightning.models.variants import VariantSpec


@dataclass(frozen=True)
class Context:
    """What `EPNNet.encode` computes once, whatever the plan."""

    batch: TrajectoryBatch  # B samples in metres
    scaled: TrajectoryBatch  # the same in network units
    targets: TargetContext | None  # encoded histories and neighbours; None for the rules
    prior: (
        Tensor | None
    )  # (B, 1, Tf, 2) the plan-free trajectory prior; None if it reads the plan, or for a rule


def tile_plans(batch: TrajectoryBatch, plans: Tensor) -> TrajectoryBatch:
    """The P x B samples of `batch` (B) under plans (P, B, Tf, 2): sample p * B + b is sample b
    with plan p."""
    p, b = plans.shape[:2]
    return replace(batch.repeat(p), plan=plans.reshape(p * b, *plans.shape[2:]))


def build_prior(settings: HeadSettings) -> nn.Module | None:
    """The rule decoded trajectories are added to (`net.cv_residual`, `net.residual_prior`), or
    None (the paper's form: plain displacements)."""
    net, shape = settings.net, settings.shape
    if not net.cv_residual:
        return None
    return residual_prior(
        net.residual_prior,
        shape.future_steps,
        net.residual_fit_steps,
        newell_delay_steps(net.newell_delay_s, shape.sample_rate_hz),
        net.lateral_decay_s * shape.sample_rate_hz,
        None  # the prior sees positions / position_scale_m
        if net.follower_gate_lateral_m is None
        else net.follower_gate_lateral_m / net.position_scale_m,
    )


class EPNNet(nn.Module):
    """A variant's network: prior, encoder, plan path and head (`head_class` built with its own
    settings `head_config`)."""

    def __init__(
        self,
        spec: VariantSpec,
        settings: HeadSettings,
        head_class: type[TrajectoryHead],
        head_config: dict,
    ) -> None:
        super().__init__()
        net, shape = settings.net, settings.shape
        self.shape = shape
        self.scales = (net.position_scale_m, net.speed_scale_mps, net.accel_scale_mps2)  # models/scaling.py
        self.prior = build_prior(settings)
        self.encoder: FeatureFusionEncoder | None = None
        self.plan: PlanPath | None = None
        enc_size = 0
        if head_class.needs_encoder:
            self.encoder = FeatureFusionEncoder(
                shape.grid_rows, shape.grid_cols, net, spec.use_speed, spec.use_accel, spec.use_plan
            )
            self.plan = PlanPath(
                net, self.encoder.out_features, spec.use_plan, shape.future_steps, shape.sample_rate_hz
            )
            enc_size = self.plan.enc_size
        self.head: TrajectoryHead = head_class(settings, enc_size, **head_config)

    @property
    def position_scale_m(self) -> float:
        """Networks see positions / this (m)."""
        return self.scales[0]

    @property
    def prior_reads_plan(self) -> bool:
        """Whether the trajectory prior depends on the ego's plan (`net.residual_prior=newell`)."""
        return bool(getattr(self.prior, "reads_plan", False))

    def check_batch(self, batch: TrajectoryBatch) -> None:
        th, tf = self.shape.history_steps, self.shape.future_steps
        if batch.hist.shape[1] != th or batch.fut.shape[1] != tf or batch.plan.shape[1] != tf:
            raise ValueError(
                f"batch has history {batch.hist.shape[1]}, future {batch.fut.shape[1]}, plan "
                f"{batch.plan.shape[1]} steps; the model expects {th} / {tf} / {tf}"
            )

    def scaled(self, batch: TrajectoryBatch) -> TrajectoryBatch:
        """The batch in the networks' units (models/scaling.py)."""
        return scale_batch(batch, *self.scales)

    def trajectory_prior(self, scaled: TrajectoryBatch, plan: Tensor | None = None) -> Tensor:
        """What decoded trajectories are added to (B, 1, Tf, 2), network units: the rule
        `net.residual_prior` (the newell prior reads `plan` (B, Tf, 2), default scaled.plan),
        or zeros (the paper's form)."""
        if self.prior is None:
            return scaled.fut.new_zeros(scaled.batch_size, 1, *scaled.fut.shape[1:])
        if self.prior_reads_plan:
            return self.prior(scaled, plan)
        return self.prior(scaled.hist)

    def encode(self, batch: TrajectoryBatch, distinct: bool = False) -> Context:
        """The plan-independent part of a batch in metres. `distinct`: every sample is its own
        target row (a scene's targets), so none is searched for (torch.export needs that)."""
        self.check_batch(batch)
        scaled = self.scaled(batch)
        targets = None if self.encoder is None else self.encoder.encode_targets(scaled, distinct=distinct)
        # (B, 1, Tf, 2); the rules read whole samples, the newell prior the plan: none here
        prior = None if targets is None or self.prior_reads_plan else self.trajectory_prior(scaled)
        return Context(batch=batch, scaled=scaled, targets=targets, prior=prior)

    def distinct_rows(self, context: Context, plans: Tensor) -> tuple[Tensor, Tensor] | None:
        """Under causal conditioning, the P x B rows of plans (P, B, Tf, 2) whose conditioned plan
        is new for their sample: (kept (R,) row indices, inverse (P * B,): row i's outputs are kept
        row inverse[i]'s). A target that cannot react to a plan sees the ego's constant-velocity
        extrapolation under every such plan, so its rows repeat one another exactly. None where
        every row is its own (paper conditioning, a prior that reads the plan, training, P = 1)."""
        path = self.plan
        if plans.shape[0] == 1 or path is None or path.gate is None or self.prior_reads_plan or self.training:
            return None
        p, b = plans.shape[:2]
        scaled = plans.reshape(p * b, *plans.shape[2:]) / self.position_scale_m  # (P*B, Tf, 2)
        sample = torch.arange(b, device=plans.device).repeat(p)  # (P*B,)
        seen = causal_plan(scaled, context.scaled.ego_hist[sample], path.gate)  # (P*B, Tf, 2)
        key = torch.cat([sample.unsqueeze(1).to(seen.dtype), seen.flatten(1)], dim=1)  # (P*B, 1 + 2Tf)
        _, inverse = torch.unique(key, dim=0, return_inverse=True)  # (P*B,) into the R distinct keys
        rows = torch.arange(p * b, device=plans.device)
        kept = torch.full((int(inverse.max()) + 1,), p * b, dtype=rows.dtype, device=rows.device)
        kept = kept.scatter_reduce(0, inverse, rows, reduce="amin")  # (R,) each key's first row
        return kept, inverse

    def condition(
        self, context: Context, plans: Tensor | None = None, rows: Tensor | None = None
    ) -> HeadInputs:
        """What the head reads under P plans (P, B, Tf, 2), metres relative to each target (None:
        the batch's own plan, P = 1), for P x B rows: row p * B + b is sample b under plan p;
        `rows` (R,) (`distinct_rows`): only those."""
        scaled = context.scaled
        b = scaled.batch_size
        plan = scaled.plan if plans is None else plans.reshape(-1, *plans.shape[2:]) / self.position_scale_m
        p = plan.shape[0] // b if b else 1
        if self.encoder is None:  # a rule without parameters: it reads whole samples in metres
            batch = context.batch if plans is None else tile_plans(context.batch, plans)
            return HeadInputs(enc=None, prior=None, scaled=None, batch=batch)
        if rows is not None:  # only these rows (distinct_rows: a plan-free prior)
            plan, sample = plan[rows], rows % b  # (R, Tf, 2), (R,)
        else:  # row p * B + b is sample b
            sample = torch.arange(b, device=plan.device).repeat(p) if p > 1 else None  # (P*B,)
        if context.prior is None:  # the newell prior reads the plan: one per plan, from whole samples
            assert rows is None
            prior = self.trajectory_prior(scaled if p == 1 else scaled.repeat(p), plan)  # (P*B, 1, Tf, 2)
        else:
            prior = context.prior if sample is None else context.prior[sample]
        targets, ego_cell, ego_hist = context.targets, scaled.ego_cell, scaled.ego_hist
        if sample is not None:  # only what the plan path reads is gathered, not the neighbours
            targets = TargetContext(targets.social_nei, targets.enc_dyn, targets.row[sample])
            ego_cell, ego_hist = ego_cell[sample], ego_hist[sample]
        enc, prior = self.plan(self.encoder, targets, plan, ego_cell, prior, ego_hist, self.head.own_path)
        if sample is None:
            return HeadInputs(enc=enc, prior=prior, scaled=scaled, batch=context.batch)
        return HeadInputs(enc=enc, prior=prior, scaled=None, batch=None)

    def predict(
        self,
        context: Context,
        plans: Tensor | None = None,
        z: Tensor | None = None,
        distinct_plans: bool = False,
    ) -> tuple[Tensor, Tensor | None]:
        """Trajectories under P plans (P, B, Tf, 2), metres relative to each target (None: the
        batch's own), with latent draws z (B, K, L) shared by all plans (None: drawn here) ->
        pred (P, B, K, Tf, 2) in metres relative to each target, probs (P, B, K) or None.
        `distinct_plans`: each target is decoded once per plan it can tell apart (`distinct_rows`;
        the same outputs, for the rows the others repeat; not under torch.export)."""
        b = context.batch.batch_size
        p = 1 if plans is None else plans.shape[0]
        shared = z is not None or not self.head.samples_endpoints  # no draw of its own per row
        found = (
            self.distinct_rows(context, plans) if plans is not None and distinct_plans and shared else None
        )
        zs = None if z is None else z.repeat(p, 1, 1)  # (P*B, K, L)
        if found is None:
            pred, probs = self.head.predict(self.condition(context, plans), z=zs)
        else:
            kept, inverse = found
            pred, probs = self.head.predict(
                self.condition(context, plans, kept), z=None if zs is None else zs[kept]
            )
            pred, probs = pred[inverse], None if probs is None else probs[inverse]
        return pred.view(p, b, *pred.shape[1:]), None if probs is None else probs.view(p, b, -1)

    def loss(self, context: Context) -> tuple[Tensor, dict[str, Tensor]]:
        """The training objective under the batch's own plan, network units: (total, named parts)."""
        return self.head.loss(self.condition(context))

    def forward(self, batch: TrajectoryBatch) -> tuple[Tensor, Tensor | None]:
        """pred (B, K, Tf, 2) in metres and probs (B, K) or None, under the batch's plan."""
        pred, probs = self.predict(self.encode(batch))
        return pred[0], None if probs is None else probs[0]
