"""Feature-fusion encoder: histories, social tensors, ego plan -> environment vector enc (paper §IV-A).

The encoder has two parts:

- `encode_targets` (plan-independent): the target's and its neighbours' histories, enc_dyn,
  and the neighbour branch of the social pooling. It depends only on the target row (a target
  at one time step), so it runs once per distinct row of a batch: a target selected by several
  egos is one row, encoded once and gathered for each of its samples.
- `encode_plan` (plan-dependent): the ego-plan encoder and the plan branch, once per sample
  (or per candidate plan).

`forward(batch)` is the two in sequence and equals the paper's single pass.
"""

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.models.history_encoder import HistoryEncoder, StreamEncoder
from epn_lightning.models.social import SocialPooling
from epn_lightning.models.variants import NetConfig


@dataclass
class TargetContext:
    """Plan-independent encoding of U distinct target rows, and which row each sample is."""

    social_nei: Tensor  # (U, branch_features) pooled neighbour branch
    enc_dyn: Tensor  # (U, dyn_size)
    row: Tensor  # (B,) int64 index into the U rows


def distinct_target_rows(batch: TrajectoryBatch) -> tuple[Tensor, Tensor]:
    """(first (U,), row (B,)): the first sample of each distinct (recording, target, frame) and
    the distinct row of every sample (both the identity when no two samples share a row).

    A target row's history and neighbours are the same in all its samples (only the ego and
    its plan differ); a batch where they are not is refused."""
    key = torch.stack([batch.recording, batch.target_id, batch.frame], dim=1)  # (B, 3)
    _, row = torch.unique(key, dim=0, return_inverse=True)  # row (B,)
    b = batch.batch_size
    count = int(row.max()) + 1 if b else 0
    order = torch.arange(b, device=row.device)
    if count == b:  # all distinct: every sample is its own row, in batch order
        return order, order
    first = torch.full((count,), b, dtype=torch.int64, device=row.device)
    first = first.scatter_reduce(0, row, order, reduce="amin")  # (U,)
    if not torch.equal(batch.hist, batch.hist[first[row]]):
        raise ValueError("samples with the same (recording, target_id, frame) have different histories")
    return first, row


class FeatureFusionEncoder(nn.Module):
    """enc = concat(enc_social, enc_dyn): (TrajectoryBatch) -> (B, out_features).

    Target and neighbour histories go through one shared HistoryEncoder in a single call;
    neighbours are pooled from their grid cells (t_nei), the encoded ego plan from the ego's
    cell (t_plan, only with `use_plan`).
    """

    def __init__(
        self,
        rows: int,
        cols: int,
        net: NetConfig | None = None,
        use_speed: bool = True,
        use_accel: bool = True,
        use_plan: bool = True,
    ):
        super().__init__()
        net = net or NetConfig()
        self.rows, self.cols = rows, cols
        self.history = HistoryEncoder(
            use_speed, use_accel, net.embedding, net.encoder_hidden, net.fused_size, net.leaky_slope
        )
        self.dynamics = nn.Sequential(nn.Linear(net.fused_size, net.dyn_size), nn.LeakyReLU(net.leaky_slope))
        self.plan = StreamEncoder(2, net.embedding, net.plan_hidden, net.leaky_slope) if use_plan else None
        self.social = SocialPooling(
            net.fused_size,
            net.plan_hidden if use_plan else None,
            rows,
            cols,
            net.conv1_channels,
            net.conv2_channels,
            net.conv1_kernel,
            net.conv2_kernel,
            net.pool_kernel,
            net.pool_padding,
        )
        self.out_features = self.social.out_features + net.dyn_size

    def encode_targets(self, batch: TrajectoryBatch, distinct: bool = False) -> TargetContext:
        """The plan-independent part, once per distinct target row of the batch. `distinct`: the
        caller knows every sample is its own row (a scene's targets), so none is searched for
        (no data-dependent shapes, which torch.export needs)."""
        if distinct:
            order = torch.arange(batch.batch_size, device=batch.hist.device)  # (B,)
            first, row = order, order
        else:
            first, row = distinct_target_rows(batch)
        u = first.shape[0]
        nbr_row = row[batch.nbr_sample]  # (N,) distinct row of each neighbour's sample
        targets = batch.hist, batch.hist_speed, batch.hist_accel
        nbrs = batch.nbr_hist, batch.nbr_speed, batch.nbr_accel, batch.nbr_valid, batch.nbr_cell
        if not distinct and u < batch.batch_size:  # keep one copy of each row's target and neighbours
            keep = first[nbr_row] == batch.nbr_sample  # (N,)
            nbr_row = nbr_row[keep]
            targets = tuple(tensor[first] for tensor in targets)
            nbrs = tuple(tensor[keep] for tensor in nbrs)
        hist, hist_speed, hist_accel = targets
        nbr_hist, nbr_speed, nbr_accel, nbr_valid, nbr_cell = nbrs
        valid = torch.cat([torch.ones_like(hist[..., 0], dtype=torch.bool), nbr_valid])  # (U+N, Th)
        fused = self.history(
            torch.cat([hist, nbr_hist]),  # (U+N, Th, 2)
            torch.cat([hist_speed, nbr_speed]),  # (U+N, Th)
            torch.cat([hist_accel, nbr_accel]),  # (U+N, Th)
            valid,
        )  # (U+N, fused)
        nei_map = self.social.nei.forward_cells(fused[u:], nbr_row, nbr_cell, u, self.rows, self.cols)
        return TargetContext(
            social_nei=self.social.pool_branch(nei_map),  # (U, branch_features)
            enc_dyn=self.dynamics(fused[:u]),  # (U, dyn)
            row=row,
        )

    def encode_plan(self, context: TargetContext, plan: Tensor, ego_cell: Tensor) -> Tensor:
        """enc for each sample: plan (B, Tf, 2), ego_cell (B,) -> (B, out_features)."""
        parts = [context.social_nei[context.row]]  # [(B, branch_features)]
        if self.plan is not None:
            b = plan.shape[0]
            plan_state = self.plan(plan)  # (B, plan_hidden)
            samples = torch.arange(b, device=plan.device)  # (B,)
            plan_map = self.social.plan.forward_cells(plan_state, samples, ego_cell, b, self.rows, self.cols)
            parts.append(self.social.pool_branch(plan_map))
        parts.append(context.enc_dyn[context.row])
        return torch.cat(parts, dim=-1)  # (B, out_features)

    def forward(self, batch: TrajectoryBatch) -> Tensor:
        return self.encode_plan(self.encode_targets(batch), batch.plan, batch.ego_cell)
