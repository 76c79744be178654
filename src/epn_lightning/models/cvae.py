"""Endpoint CVAE (PECNet style, paper eqs. 19-21): E_end, E_latent, D_latent and latent sampling."""

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def mlp(in_features: int, hidden: Sequence[int], out_features: int) -> nn.Sequential:
    """Linear layers with ReLU between them; the last layer is linear."""
    sizes = [in_features, *hidden, out_features]
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def mlp_modes(net: nn.Sequential, shared: Tensor, per_mode: Tensor) -> Tensor:
    """net(concat(shared, per_mode)) for K modes, the shared part projected once per sample.

    net: an `mlp` whose first layer takes S + F features; shared (B, S), per_mode (B, K, F)
    -> (B, K, out). Equal to running net on the K concatenations, with K times fewer
    multiply-adds for the shared columns of the first layer.
    """
    first = net[0]
    s = shared.shape[-1]
    hidden = F.linear(shared, first.weight[:, :s], first.bias).unsqueeze(1)  # (B, 1, H1)
    hidden = hidden + F.linear(per_mode, first.weight[:, s:])  # (B, K, H1)
    return net[1:](hidden)  # (B, K, out)


def kl_per_dim(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(N(mu, sigma^2) || N(0, 1)) per latent dim, mean over the batch: (B, L) -> (L,)."""
    return (-0.5 * (1.0 + logvar - mu.square() - logvar.exp())).mean(dim=0)


def kl_to_standard_normal(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(N(mu, sigma^2) || N(0, I)) summed over the latent dims, mean over the batch: (B, L) -> ()."""
    return kl_per_dim(mu, logvar).sum()


class EndpointCVAE(nn.Module):
    """Endpoints G (relative to the target's position at t) conditioned on enc.

    E_end: 2 -> end_feature; E_latent: enc + end_feature -> (mu, log sigma^2);
    D_latent: enc + z -> endpoint G_bar.
    """

    def __init__(
        self,
        enc_size: int,
        end_hidden: Sequence[int] = (8, 16),
        end_feature: int = 16,
        latent_dim: int = 16,
        latent_hidden: Sequence[int] = (128, 64),
        dlatent_hidden: Sequence[int] = (256, 128),
    ):
        super().__init__()
        self.latent_dim = latent_dim
        self.end_feature = end_feature
        self.end_encoder = mlp(2, end_hidden, end_feature)  # E_end
        self.latent_encoder = mlp(enc_size + end_feature, latent_hidden, 2 * latent_dim)  # E_latent
        self.latent_decoder = mlp(enc_size + latent_dim, dlatent_hidden, 2)  # D_latent

    def encode_endpoint(self, endpoint: Tensor) -> Tensor:
        """E_end: (..., 2) -> (..., end_feature)."""
        return self.end_encoder(endpoint)

    def posterior(self, enc: Tensor, goal: Tensor) -> tuple[Tensor, Tensor]:
        """enc (B, E), true endpoint goal (B, 2) -> mu (B, L), logvar (B, L)."""
        stats = self.latent_encoder(torch.cat([enc, self.encode_endpoint(goal)], dim=-1))  # (B, 2L)
        mu, logvar = stats.chunk(2, dim=-1)
        return mu, logvar

    def decode(self, enc: Tensor, z: Tensor) -> Tensor:
        """D_latent: enc (B, E), z (B, K, L) -> endpoints G_bar (B, K, 2)."""
        return mlp_modes(self.latent_decoder, enc, z)

    @staticmethod
    def reparameterize(mu: Tensor, logvar: Tensor) -> Tensor:
        """z = mu + sigma * eps: (B, L) -> (B, L)."""
        return mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)

    def sample_prior(
        self, batch_size: int, k: int, sigma_t: float, like: Tensor, generator: torch.Generator | None = None
    ) -> Tensor:
        """z ~ N(0, sigma_T^2 I), the truncation trick of PECNet: -> (B, K, L), on like's device
        and dtype; from `generator` when given (it must be on that device), else the global RNG."""
        shape = (batch_size, k, self.latent_dim)
        return sigma_t * torch.randn(shape, device=like.device, dtype=like.dtype, generator=generator)
