"""LSTM trajectory decoders: endpoint-conditioned (EPN) and manoeuvre-conditioned (CS-LSTM / PCS-LSTM)."""

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class TrajectoryDecoder(nn.Module):
    """The same input at each of T_f steps -> LSTM -> per-step displacement -> cumulative sum.

    The target's position at t is the origin of every sample, so the cumulative sum of the
    displacements is the trajectory (paper eqs. 27-28 with x_t = y_t = 0): (M, I) -> (M, T_f, 2).
    """

    def __init__(self, input_size: int, hidden: int = 128, future_steps: int = 25):
        super().__init__()
        self.future_steps = future_steps
        self.lstm = nn.LSTM(input_size, hidden, batch_first=True)
        self.output = nn.Linear(hidden, 2)

    def forward(self, x: Tensor) -> Tensor:
        steps = x.unsqueeze(1).expand(-1, self.future_steps, -1)  # (M, T_f, I)
        out, _ = self.lstm(steps)  # (M, T_f, hidden)
        return self.output(out).cumsum(dim=1)  # (M, T_f, 2)


class ManeuverDecoder(nn.Module):
    """Lateral (3) and longitudinal (2) softmax heads on enc, and a decoder on concat(enc, one-hots).

    Mode m of the 6 is lateral m // lon_classes, longitudinal m % lon_classes; its probability
    is p_lat * p_lon.
    """

    def __init__(
        self,
        enc_size: int,
        hidden: int = 128,
        future_steps: int = 25,
        lat_classes: int = 3,
        lon_classes: int = 2,
    ):
        super().__init__()
        self.lat_classes = lat_classes
        self.lon_classes = lon_classes
        self.lat_head = nn.Linear(enc_size, lat_classes)
        self.lon_head = nn.Linear(enc_size, lon_classes)
        self.decoder = TrajectoryDecoder(enc_size + lat_classes + lon_classes, hidden, future_steps)

    @property
    def num_modes(self) -> int:
        return self.lat_classes * self.lon_classes

    def classify(self, enc: Tensor) -> tuple[Tensor, Tensor]:
        """enc (B, E) -> lateral logits (B, 3), longitudinal logits (B, 2)."""
        return self.lat_head(enc), self.lon_head(enc)

    def mode_probs(self, lat_logits: Tensor, lon_logits: Tensor) -> Tensor:
        """p_lat ⊗ p_lon flattened lateral-major: (B, 3), (B, 2) -> (B, 6)."""
        outer = lat_logits.softmax(-1).unsqueeze(-1) * lon_logits.softmax(-1).unsqueeze(-2)  # (B, 3, 2)
        return outer.flatten(1)  # (B, 6)

    def decode(self, enc: Tensor, lat: Tensor, lon: Tensor) -> Tensor:
        """Trajectory for given manoeuvres: enc (M, E), lat (M,), lon (M,) int64 -> (M, T_f, 2)."""
        lat_1h = F.one_hot(lat, self.lat_classes).to(enc.dtype)  # (M, 3)
        lon_1h = F.one_hot(lon, self.lon_classes).to(enc.dtype)  # (M, 2)
        return self.decoder(torch.cat([enc, lat_1h, lon_1h], dim=-1))

    def decode_all(self, enc: Tensor) -> Tensor:
        """All manoeuvre trajectories in one decoder call: enc (B, E) -> (B, 6, T_f, 2)."""
        b, m = enc.shape[0], self.num_modes
        modes = torch.arange(m, device=enc.device)  # (6,)
        lat = (modes // self.lon_classes).repeat(b)  # (B*6,)
        lon = (modes % self.lon_classes).repeat(b)  # (B*6,)
        enc_m = enc.unsqueeze(1).expand(b, m, enc.shape[-1]).reshape(b * m, -1)  # (B*6, E)
        return self.decode(enc_m, lat, lon).view(b, m, -1, 2)  # (B, 6, T_f, 2)
