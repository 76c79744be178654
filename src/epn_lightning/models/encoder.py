"""Feature-fusion encoder: histories, social tensors, ego plan -> environment vector enc (paper §IV-A)."""

import torch
from torch import Tensor, nn

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.models.history_encoder import HistoryEncoder, StreamEncoder
from epn_lightning.models.social import SocialPooling, scatter_to_grid
from epn_lightning.models.variants import NetConfig


class FeatureFusionEncoder(nn.Module):
    """enc = concat(enc_social, enc_dyn): (TrajectoryBatch) -> (B, out_features).

    Target and neighbour histories go through one shared HistoryEncoder in a single call;
    neighbours are scattered into the target-centred grid (t_nei), the encoded ego plan into
    the ego's cell (t_plan, only with `use_plan`).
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

    def forward(self, batch: TrajectoryBatch) -> Tensor:
        b = batch.batch_size
        valid = torch.cat(
            [torch.ones_like(batch.hist[..., 0], dtype=torch.bool), batch.nbr_valid]
        )  # (B+N, Th)
        fused = self.history(
            torch.cat([batch.hist, batch.nbr_hist]),  # (B+N, Th, 2)
            torch.cat([batch.hist_speed, batch.nbr_speed]),  # (B+N, Th)
            torch.cat([batch.hist_accel, batch.nbr_accel]),  # (B+N, Th)
            valid,
        )  # (B+N, fused)
        enc_dyn = self.dynamics(fused[:b])  # (B, dyn)
        t_nei = scatter_to_grid(fused[b:], batch.nbr_sample, batch.nbr_cell, b, self.rows, self.cols)
        t_plan = None
        if self.plan is not None:
            plan_state = self.plan(batch.plan)  # (B, plan_hidden)
            samples = torch.arange(b, device=batch.plan.device)  # (B,)
            t_plan = scatter_to_grid(plan_state, samples, batch.ego_cell, b, self.rows, self.cols)
        enc_social = self.social(t_nei, t_plan)  # (B, social)
        return torch.cat([enc_social, enc_dyn], dim=-1)  # (B, out_features)
