"""Per-vehicle history encoders: embedding + LSTM streams and the feature-fusion FC (paper eqs. 7-11)."""

import torch
from torch import Tensor, nn


class StreamEncoder(nn.Module):
    """emb = LeakyReLU(Linear(x)); h = final hidden state of LSTM(emb): (M, T, F) -> (M, hidden).

    Steps with `valid == False` get a zero embedding, so no value recorded there reaches the
    LSTM (zero inputs instead of packed sequences: invalid steps are the leading, not yet
    observed ones, and the LSTM only sees that they were absent).
    """

    def __init__(self, in_features: int, embedding: int = 32, hidden: int = 64, leaky_slope: float = 0.1):
        super().__init__()
        self.embed = nn.Sequential(nn.Linear(in_features, embedding), nn.LeakyReLU(leaky_slope))
        self.lstm = nn.LSTM(embedding, hidden, batch_first=True)
        self.hidden = hidden

    def forward(self, x: Tensor, valid: Tensor | None = None) -> Tensor:
        emb = self.embed(x)  # (M, T, E)
        if valid is not None:
            emb = emb * valid.unsqueeze(-1).to(emb.dtype)  # (M, T, E)
        _, (h_n, _) = self.lstm(emb)  # h_n: (1, M, hidden)
        return h_n[-1]  # (M, hidden)


class HistoryEncoder(nn.Module):
    """Separate streams for position (2), speed (1), acceleration (1); an FC fuses their final states.

    Targets and neighbours share this module (paper eqs. 10-11 have the same FC form; one set of
    weights sees both). `use_speed` / `use_accel` switch the extra streams off; the fusion FC
    then only sees the remaining ones.
    """

    def __init__(
        self,
        use_speed: bool = True,
        use_accel: bool = True,
        embedding: int = 32,
        hidden: int = 64,
        fused_size: int = 64,
        leaky_slope: float = 0.1,
    ):
        super().__init__()
        self.use_speed = use_speed
        self.use_accel = use_accel
        self.position = StreamEncoder(2, embedding, hidden, leaky_slope)
        self.speed = StreamEncoder(1, embedding, hidden, leaky_slope) if use_speed else None
        self.accel = StreamEncoder(1, embedding, hidden, leaky_slope) if use_accel else None
        streams = 1 + int(use_speed) + int(use_accel)
        self.fuse = nn.Sequential(nn.Linear(streams * hidden, fused_size), nn.LeakyReLU(leaky_slope))
        self.out_features = fused_size

    def forward(self, position: Tensor, speed: Tensor, accel: Tensor, valid: Tensor | None = None) -> Tensor:
        """position (M, T, 2), speed (M, T), accel (M, T), valid (M, T) bool or None -> (M, fused)."""
        states = [self.position(position, valid)]  # [(M, hidden)]
        if self.speed is not None:
            states.append(self.speed(speed.unsqueeze(-1), valid))
        if self.accel is not None:
            states.append(self.accel(accel.unsqueeze(-1), valid))
        return self.fuse(torch.cat(states, dim=-1))  # (M, fused)
