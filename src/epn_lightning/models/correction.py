"""Endpoint correction D_end (paper eqs. 22-24): G_hat = G_bar + D_end(concat(enc, E_end(G_bar)))."""

from collections.abc import Sequence

from torch import Tensor, nn

from epn_lightning.models.cvae import mlp, mlp_modes


class EndpointCorrection(nn.Module):
    """D_end: enc (B, E), end_refine = E_end(G_bar) (B, K, F) -> offset d_offset (B, K, 2)."""

    def __init__(self, enc_size: int, end_feature: int = 16, hidden: Sequence[int] = (256, 128)):
        super().__init__()
        self.decoder = mlp(enc_size + end_feature, hidden, 2)

    def forward(self, enc: Tensor, end_refine: Tensor) -> Tensor:
        return mlp_modes(self.decoder, enc, end_refine)  # (B, K, 2)
