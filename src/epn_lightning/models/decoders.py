"""LSTM trajectory decoders: endpoint-conditioned (EPN) and manoeuvre-conditioned (CS-LSTM / PCS-LSTM).

Both decoders feed the same input vector at every one of the T_f steps. `nn.LSTM` would
recompute the input projection W_ih·x at each step; here it is computed once per sequence and
only the recurrent part is stepped (the same weights, `lstm.weight_ih_l0` etc., so checkpoints
are unchanged). The input is also given in two parts, one shared by the modes of a sample
(enc) and one per mode (E_end(G_hat) or the manoeuvre one-hots), so the shared part of the
projection is computed once per sample rather than once per mode.
"""

import contextlib
import functools
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def lstm_constant_input(lstm: nn.LSTM, input_gates: Tensor, steps: int, compiled: bool = False) -> Tensor:
    """Hidden states of a one-layer LSTM whose input is the same at every step.

    input_gates (M, 4H) = W_ih·x + b_ih + b_hh, computed once; zero initial state, PyTorch's
    gate order (i, f, g, o). Returns (M, steps, H), equal to `lstm` over `steps` copies of x.
    Under bfloat16 autocast only the matrix products run in bfloat16: the gates, the cell and
    the hidden state are kept in float32, so rounding does not accumulate over the steps.
    `compiled`: without autograd or autocast, the steps run as one torch.compile (inductor)
    program (`compiled_states`; model.compile).
    """
    w_hh = lstm.weight_hh_l0.t()  # (H, 4H)
    input_gates = input_gates.float()
    if torch.is_grad_enabled():
        return _states(input_gates, w_hh, steps)
    autocast = torch.is_autocast_enabled(input_gates.device.type)
    if compiled and not autocast:
        return compiled_states()(input_gates, w_hh, steps)
    if input_gates.device.type == "cpu":
        bf16 = autocast and torch.get_autocast_dtype("cpu") == torch.bfloat16
        return _lstm_constant_input_inference(input_gates, w_hh, steps, bf16)
    return _states(input_gates, w_hh, steps)


def _states(input_gates: Tensor, w_hh: Tensor, steps: int) -> Tensor:
    """The steps one by one, out of place (autograd, CUDA, torch.compile): input_gates (M, 4H)
    float32, w_hh (H, 4H) -> (M, steps, H)."""
    autocast = torch.is_autocast_enabled(input_gates.device.type)
    h = c = None
    states = []
    for _ in range(steps):
        if h is None:
            gates = input_gates  # (M, 4H)
        elif autocast:  # the product in autocast's precision, the sum in float32
            gates = input_gates + (h @ w_hh).float()
        else:  # one GEMM adds the recurrent product to the input gates
            gates = torch.addmm(input_gates, h, w_hh)
        i, f, g, o = gates.chunk(4, dim=-1)  # (M, H) each
        i, g, o = torch.sigmoid(i), torch.tanh(g), torch.sigmoid(o)
        c = i * g if c is None else torch.sigmoid(f) * c + i * g  # (M, H)
        h = o * torch.tanh(c)  # (M, H)
        states.append(h)
    return torch.stack(states, dim=1)  # (M, steps, H)


@functools.cache
def compiled_states() -> Callable[[Tensor, Tensor, int], Tensor]:
    """`_states` compiled once per process (torch.compile, inductor, dynamic in M): the gate
    arithmetic of a step fuses into one kernel beside its GEMM. The first call of each hidden
    size compiles (seconds); later ones reuse it."""
    return torch.compile(_states, dynamic=True)


def _lstm_constant_input_inference(input_gates: Tensor, w_hh: Tensor, steps: int, bf16: bool) -> Tensor:
    """lstm_constant_input without autograd on the CPU: the recurrent product is added by the
    GEMM itself (addmm), one sigmoid covers the contiguous gates and the cell is updated in
    place, so each step makes fewer passes over the (M, 4H) gates; the same float32 arithmetic
    up to the order of additions. With `bf16` (under bfloat16 autocast) only the recurrent
    product runs in bfloat16, as autocast would run it; gates, cell and states stay float32."""
    m, hidden = input_gates.shape[0], w_hh.shape[0]
    states = input_gates.new_empty(m, steps, hidden)  # (M, steps, H)
    gates = input_gates.clone()  # (M, 4H)
    c = input_gates.new_zeros(m, hidden)  # (M, H)
    w_low = w_hh.to(torch.bfloat16) if bf16 else None  # (H, 4H)
    # under autocast the float32 gate arithmetic must not be recast; outside it, no context at
    # all (torch.export cannot trace an autocast region)
    with torch.autocast("cpu", enabled=False) if bf16 else contextlib.nullcontext():
        for step in range(steps):
            if step and w_low is not None:
                torch.add(input_gates, states[:, step - 1].to(torch.bfloat16) @ w_low, out=gates)
            elif step:
                torch.addmm(input_gates, states[:, step - 1], w_hh, out=gates)
            act = torch.sigmoid(gates)  # (M, 4H): i, f, o used; g's slot recomputed below
            i, f, _, o = act.chunk(4, dim=-1)
            g = torch.tanh(gates[:, 2 * hidden : 3 * hidden])  # (M, H)
            c.mul_(f).addcmul_(i, g)  # c = f * c + i * g
            torch.mul(o, torch.tanh(c), out=states[:, step])  # h = o * tanh(c)
    return states


class TrajectoryDecoder(nn.Module):
    """The same input at each of T_f steps -> LSTM -> per-step displacement -> cumulative sum.

    The target's position at t is the origin of every sample, so the cumulative sum of the
    displacements is the trajectory (paper eqs. 27-28 with x_t = y_t = 0): (M, I) -> (M, T_f, 2).
    """

    def __init__(self, input_size: int, hidden: int = 128, future_steps: int = 25):
        super().__init__()
        self.future_steps = future_steps
        self.compiled = False  # model.compile: the recurrence at inference as one compiled program
        self.lstm = nn.LSTM(input_size, hidden, batch_first=True)
        self.output = nn.Linear(hidden, 2)

    def _input_bias(self) -> Tensor:
        return self.lstm.bias_ih_l0 + self.lstm.bias_hh_l0  # (4H,)

    few_sequences: int = 48
    """Below this many sequences the per-step Python loop costs more in call overhead than the
    repeated input projection saves, and `nn.LSTM` over the repeated input (the same numbers)
    runs instead."""

    def _decode_gates(self, input_gates: Tensor) -> Tensor:
        states = lstm_constant_input(self.lstm, input_gates, self.future_steps, self.compiled)  # (M, T_f, H)
        return self._trajectory(states)

    def _trajectory(self, states: Tensor) -> Tensor:
        return self.output(states).float().cumsum(dim=1)  # (M, T_f, 2), summed in float32

    def _decode_repeated(self, x: Tensor) -> Tensor:
        states, _ = self.lstm(x.unsqueeze(1).expand(-1, self.future_steps, -1))  # (M, T_f, H)
        return self._trajectory(states)

    def forward(self, x: Tensor) -> Tensor:
        """x (M, I) -> trajectory (M, T_f, 2)."""
        if x.shape[0] < self.few_sequences:
            return self._decode_repeated(x)
        return self._decode_gates(torch.addmm(self._input_bias(), x, self.lstm.weight_ih_l0.t()))

    def _decode_one_sample(self, shared: Tensor, per_mode: Tensor) -> Tensor:
        """forward_modes for one sample without autograd: (1, S), (1, K, F) -> (1, K, T_f, 2).

        The sample's shared input is folded into the input weights: nn.LSTM's recurrence runs
        over the input [1, per_mode] (K, T_f, 1 + F), whose first weight column is
        W_ih[:, :S]·shared + b_ih + b_hh, rather than over the repeated (K, T_f, S + F) input,
        so the input projection of T_f copies of the shared part is not made (the same numbers
        up to the order of additions)."""
        k = per_mode.shape[1]
        w_ih = self.lstm.weight_ih_l0  # (4H, S + F)
        s = shared.shape[-1]
        column = torch.addmm(self._input_bias(), shared, w_ih[:, :s].t())  # (1, 4H)
        weights = torch.cat([column.t(), w_ih[:, s:]], dim=1)  # (4H, 1 + F)
        x = torch.cat([per_mode.new_ones(k, 1), per_mode[0]], dim=-1)  # (K, 1 + F)
        steps = x.unsqueeze(1).expand(-1, self.future_steps, -1)  # (K, T_f, 1 + F)
        zero_state = x.new_zeros(1, k, self.lstm.hidden_size)  # (1, K, H)
        no_bias = w_ih.new_zeros(w_ih.shape[0])  # (4H,): both biases are in the first column
        params = [weights, self.lstm.weight_hh_l0, no_bias, no_bias]
        states = torch.lstm(steps, (zero_state, zero_state), params, True, 1, 0.0, False, False, True)[0]
        return self._trajectory(states).unsqueeze(0)  # (1, K, T_f, 2)

    def forward_modes(self, shared: Tensor, per_mode: Tensor) -> Tensor:
        """forward(concat(shared, per_mode)) for K modes: (B, S), (B, K, F) -> (B, K, T_f, 2)."""
        b, k = per_mode.shape[:2]
        if b * k < self.few_sequences and b == 1 and not torch.is_grad_enabled():
            return self._decode_one_sample(shared, per_mode)
        if b * k < self.few_sequences:
            x = torch.cat([shared.unsqueeze(1).expand(-1, k, -1), per_mode], dim=-1)  # (B, K, S + F)
            return self._decode_repeated(x.reshape(b * k, -1)).view(b, k, self.future_steps, 2)
        w_ih = self.lstm.weight_ih_l0  # (4H, S + F)
        s = shared.shape[-1]
        gates_shared = torch.addmm(self._input_bias(), shared, w_ih[:, :s].t())  # (B, 4H)
        gates = gates_shared.unsqueeze(1) + F.linear(per_mode, w_ih[:, s:])  # (B, K, 4H)
        return self._decode_gates(gates.reshape(b * k, -1)).view(b, k, self.future_steps, 2)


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

    def _one_hots(self, lat: Tensor, lon: Tensor, dtype: torch.dtype) -> Tensor:
        """(..., ) int64 manoeuvres -> (..., 3 + 2) concatenated one-hots."""
        return torch.cat(
            [F.one_hot(lat, self.lat_classes).to(dtype), F.one_hot(lon, self.lon_classes).to(dtype)], dim=-1
        )

    def decode(self, enc: Tensor, lat: Tensor, lon: Tensor) -> Tensor:
        """Trajectory for given manoeuvres: enc (M, E), lat (M,), lon (M,) int64 -> (M, T_f, 2)."""
        per_mode = self._one_hots(lat, lon, enc.dtype).unsqueeze(1)  # (M, 1, 5)
        return self.decoder.forward_modes(enc, per_mode)[:, 0]

    def decode_all(self, enc: Tensor) -> Tensor:
        """All manoeuvre trajectories in one decoder call: enc (B, E) -> (B, 6, T_f, 2)."""
        modes = torch.arange(self.num_modes, device=enc.device)  # (6,)
        one_hots = self._one_hots(modes // self.lon_classes, modes % self.lon_classes, enc.dtype)  # (6, 5)
        per_mode = one_hots.unsqueeze(0).expand(enc.shape[0], -1, -1)  # (B, 6, 5)
        return self.decoder.forward_modes(enc, per_mode)  # (B, 6, T_f, 2)
