"""Endpoint correction D_end (paper eqs. 22-24): G_hat = G_bar + D_end(concat(enc, E_end(G_bar)))."""

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from epn_lightning.models.cvae import mlp


class EndpointCorrection(nn.Module):
    """D_end: enc (M, E), end_refine = E_end(G_bar) (M, F) -> offset d_offset (M, 2)."""

    def __init__(self, enc_size: int, end_feature: int = 16, hidden: Sequence[int] = (256, 128)):
        super().__init__()
        self.decoder = mlp(enc_size + end_feature, hidden, 2)

    def forward(self, enc: Tensor, end_refine: Tensor) -> Tensor:
        return self.decoder(torch.cat([enc, end_refine], dim=-1))  # (M, 2)
