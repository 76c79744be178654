"""`PlanPath`: the ego's plan into enc and the trajectory prior, the one step that every pass
(training, evaluation, what-if prediction, export) takes for the plan."""

from collections.abc import Callable

import torch
from torch import Tensor, nn

from epn_lightning.extrapolation import constant_velocity
from epn_lightning.models.encoder import FeatureFusionEncoder, TargetContext
from epn_lightning.models.plan.causal import REACTION_GATE_M, causal_plan, cut_in_steps, reacts_by_step
from epn_lightning.models.plan.frames import plan_in_frame
from epn_lightning.models.plan.gain import PlanGain, longitudinal_addition
from epn_lightning.models.plan.krauss import KraussHeadway, KraussParams, krauss_reaction
from epn_lightning.models.plan.newell import newell_delay_steps, newell_reaction
from epn_lightning.models.variants import NetConfig


class PlanPath(nn.Module):
    """(encoded targets, plan) -> (enc, prior), network units, in four steps:

    1. who sees the plan (`net.plan_conditioning`, causal.py); under time_causal a target sees
       it only through the delayed gain (step 4), from the steps by which the plan has entered
       its lane, so the prediction at step h reads the plan up to h - newell_delay_s;
    2. the plan in `net.plan_frame` (frames.py) into the encoder's plan LSTM and t_plan branch;
    3. with `net.plan_fusion=grid_direct`, the plan LSTM's state also enters enc, before enc_dyn;
    4. with `net.plan_gain`, the learned gain on the ego's deviation is added to the prior (gain.py),
       with `net.plan_gain_cut_in` also a learnt reaction to the plan entering the target's lane;
       with `net.plan_gain_signal=newell` its delayed term reads Newell's reaction to the plan
       that the target sees (newell.py) instead of the delayed deviation; with
       `net.newell_reaction_fixed` that reaction is also added at gain 1, outside the gain;
       `net.reaction_model=krauss` makes it Krauss's safe-speed reaction (krauss.py), which
       reads the plan up to h - 1 step. The reaction holds back the target's free path: its
       prior, or with `net.reaction_free_path=network` the head's own path (`own_path`) decoded
       from enc and the prior before the plan's terms, the network's prediction under the ego's
       constant velocity (time_causal only), not trained through. With
       `net.krauss_tau_learnt` Krauss's headway is each target's, learnt from enc.

    A variant without the plan input has neither the fusion nor the gain; its enc is the
    encoder's (the plan is not read).
    """

    def __init__(
        self,
        net: NetConfig,
        encoder_features: int,
        uses_plan: bool,
        future_steps: int,
        sample_rate_hz: float,
    ) -> None:
        super().__init__()
        self.frame = net.plan_frame
        gated = net.plan_conditioning in ("causal", "time_causal")
        self.lane_gate = REACTION_GATE_M / net.position_scale_m  # the ego in the target's lane
        self.gate = self.lane_gate if gated else None
        self.time_causal = net.plan_conditioning == "time_causal"
        self.spacing = net.newell_spacing_m / net.position_scale_m
        self.delay_steps = newell_delay_steps(net.newell_delay_s, sample_rate_hz)
        self.fixed_newell = uses_plan and net.newell_reaction_fixed
        self.network_free = net.reaction_free_path == "network"
        self.krauss = (
            KraussParams(
                tau_s=net.krauss_tau_s,
                decel_mps2=net.krauss_decel_mps2,
                accel_mps2=net.krauss_accel_mps2,
                emergency_mps2=net.krauss_emergency_mps2,
                spacing_m=net.newell_spacing_m,
                headroom_mps=net.krauss_headroom_mps,
                step_s=1.0 / sample_rate_hz,
                metres_per_unit=net.position_scale_m,
            )
            if net.reaction_model == "krauss"
            else None
        )
        self.direct = uses_plan and net.plan_fusion == "grid_direct"
        self.enc_size = encoder_features + (net.plan_hidden if self.direct else 0)
        self.gain = (
            PlanGain(
                self.enc_size,
                future_steps,
                self.delay_steps,
                net.plan_hidden,
                net.leaky_slope,
                instant=not self.time_causal,
                cut_in=net.plan_gain_cut_in,
                signal=net.plan_gain_signal,
            )
            if uses_plan and net.plan_gain
            else None
        )
        self.headway = (
            KraussHeadway(self.enc_size, net.plan_hidden, net.leaky_slope, net.krauss_tau_s)
            if uses_plan and self.krauss is not None and net.krauss_tau_learnt
            else None
        )

    def forward(
        self,
        encoder: FeatureFusionEncoder,
        targets: TargetContext,
        plan: Tensor,
        ego_cell: Tensor,
        prior: Tensor,
        ego_hist: Tensor,
        own_path: Callable[[Tensor, Tensor], Tensor] | None = None,
    ) -> tuple[Tensor, Tensor]:
        """plan (B, Tf, 2), ego_cell (B,), prior (B, 1, Tf, 2), ego_hist (B, Th, 2), all of the
        same B rows (targets.row) -> enc (B, enc_size), prior (B, 1, Tf, 2). `own_path`
        ((enc, prior) -> (B, Tf, 2), the head's) is read under `net.reaction_free_path=network`."""
        needs_cut_in = self.gain is not None and self.gain.cut_in  # the gate is on (NetConfig checks)
        entered = reacts_by_step(plan, ego_hist, self.gate) if self.time_causal or needs_cut_in else None
        cut_in = cut_in_steps(entered) if needs_cut_in else None  # (B, Tf)
        reacting = entered if self.time_causal else None  # (B, Tf): the gain's deviation counts from here
        learnt = self.gain is not None and self.gain.newell
        needs_cv = self.time_causal or learnt or self.fixed_newell
        ego_cv = constant_velocity(ego_hist, plan.shape[1]) if needs_cv else None  # (B, Tf, 2)
        if self.time_causal:  # enc reads what the ego's history says; the plan enters the gain only
            seen = ego_cv
        else:
            plan = plan if self.gate is None else causal_plan(plan, ego_hist, self.gate)
            seen = plan
        plan_in = plan_in_frame(self.frame, seen, prior)  # (B, Tf, 2)
        enc = encoder.encode_plan(targets, plan_in, ego_cell)  # (B, E): [t_nei, t_plan branches, enc_dyn]
        if self.direct:
            dyn = targets.enc_dyn.shape[1]
            enc = torch.cat([enc[:, :-dyn], encoder.plan(plan_in), enc[:, -dyn:]], dim=-1)
        reaction = None
        if learnt or self.fixed_newell:  # what the target sees of the plan: step by step under time_causal
            path = torch.where(entered.unsqueeze(-1), plan, ego_cv) if self.time_causal else plan
            free = self.free_path(enc, prior, own_path)  # (B, Tf) the target's own longitudinal path
            reaction = (
                newell_reaction(path, ego_cv, ego_hist, free, self.lane_gate, self.delay_steps, self.spacing)
                if self.krauss is None
                else krauss_reaction(path, ego_cv, ego_hist, free, self.lane_gate, self.krauss, self.tau(enc))
            )  # (B, Tf)
        if self.gain is not None:
            prior = prior + self.gain(
                enc, plan, reacting, cut_in, reaction if learnt else None
            )  # (B, 1, Tf, 2)
        if self.fixed_newell:
            prior = prior + longitudinal_addition(reaction)  # (B, 1, Tf, 2)
        return enc, prior

    def tau(self, enc: Tensor) -> Tensor | None:
        """Each target's Krauss headway (B,) in s from enc (B, E), or None for the fixed one."""
        return None if self.headway is None else self.headway(enc)

    def free_path(
        self, enc: Tensor, prior: Tensor, own_path: Callable[[Tensor, Tensor], Tensor] | None
    ) -> Tensor:
        """(B, Tf): the longitudinal path the reaction holds back, from enc (B, E) and the prior
        (B, 1, Tf, 2) before the plan's terms: the prior's, or the head's own (detached)."""
        if not self.network_free:
            return prior[:, 0, :, 1]
        if own_path is None:
            raise ValueError("net.reaction_free_path=network needs the head's own_path")
        return own_path(enc, prior).detach()[..., 1]  # (B, Tf)
