"""Straightforward reference implementations of the model's fast paths (not collected by pytest).

They are the forms the paper writes down and the code used before the restructuring: every
decoder step through `nn.LSTM` with its input repeated T_f times, dense social tensors through
dense convolutions, every sample's histories encoded on their own, concatenated MLP inputs per
mode. Tests compare the module's outputs and gradients with them on the same parameters.
"""

import torch
from torch import Tensor

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.models.decoders import TrajectoryDecoder
from epn_lightning.models.encoder import FeatureFusionEncoder
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.models.social import scatter_to_grid


def decoder_reference(decoder: TrajectoryDecoder, x: Tensor) -> Tensor:
    """nn.LSTM over T_f copies of x (M, I) -> (M, T_f, 2)."""
    steps = x.unsqueeze(1).expand(-1, decoder.future_steps, -1)  # (M, T_f, I)
    out, _ = decoder.lstm(steps)  # (M, T_f, H)
    return decoder.output(out).cumsum(dim=1)


def encoder_reference(encoder: FeatureFusionEncoder, batch: TrajectoryBatch) -> Tensor:
    """Every sample's histories encoded, dense grids, dense convolutions -> (B, E)."""
    b = batch.batch_size
    valid = torch.cat([torch.ones_like(batch.hist[..., 0], dtype=torch.bool), batch.nbr_valid])
    fused = encoder.history(
        torch.cat([batch.hist, batch.nbr_hist]),
        torch.cat([batch.hist_speed, batch.nbr_speed]),
        torch.cat([batch.hist_accel, batch.nbr_accel]),
        valid,
    )  # (B+N, fused)
    t_nei = scatter_to_grid(fused[b:], batch.nbr_sample, batch.nbr_cell, b, encoder.rows, encoder.cols)
    t_plan = None
    if encoder.plan is not None:
        samples = torch.arange(b)
        t_plan = scatter_to_grid(
            encoder.plan(batch.plan), samples, batch.ego_cell, b, encoder.rows, encoder.cols
        )
    return torch.cat([encoder.social(t_nei, t_plan), encoder.dynamics(fused[:b])], dim=-1)


def endpoint_reference(model: TrajectoryModule, enc: Tensor, z: Tensor, prior: Tensor) -> dict[str, Tensor]:
    """The CVAE, correction and decoder on B*K concatenated rows: z (B, K, L)."""
    b, k, _ = z.shape
    origin = prior[:, 0, -1]  # (B, 2)
    enc_k = enc.unsqueeze(1).expand(b, k, enc.shape[-1]).reshape(b * k, -1)  # (B*K, E)
    g_bar = model.network.head.cvae.latent_decoder(
        torch.cat([enc_k, z.reshape(b * k, -1)], dim=-1)
    )  # (B*K, 2)
    g_hat = g_bar
    if model.network.head.applies_correction:
        g_in = g_bar.detach() if model.network.head.correction_detach else g_bar
        offset = model.network.head.correction.decoder(
            torch.cat([enc_k, model.network.head.cvae.encode_endpoint(g_in)], dim=-1)
        )
        g_hat = g_bar + offset
    traj = decoder_reference(
        model.network.head.decoder, torch.cat([enc_k, model.network.head.cvae.encode_endpoint(g_hat)], dim=-1)
    )
    return {
        "g_bar": g_bar.view(b, k, 2) + origin.unsqueeze(1),
        "g_hat": g_hat.view(b, k, 2) + origin.unsqueeze(1),
        "pred": traj.view(b, k, -1, 2) + prior,
    }


def maneuver_all_reference(model: TrajectoryModule, enc: Tensor) -> Tensor:
    """All 6 manoeuvre trajectories from B*6 concatenated decoder inputs -> (B, 6, T_f, 2)."""
    maneuver = model.network.head.maneuver
    b, m = enc.shape[0], maneuver.num_modes
    modes = torch.arange(m)
    lat = torch.nn.functional.one_hot((modes // maneuver.lon_classes).repeat(b), maneuver.lat_classes)
    lon = torch.nn.functional.one_hot((modes % maneuver.lon_classes).repeat(b), maneuver.lon_classes)
    enc_m = enc.unsqueeze(1).expand(b, m, enc.shape[-1]).reshape(b * m, -1)
    x = torch.cat([enc_m, lat.float(), lon.float()], dim=-1)
    return decoder_reference(maneuver.decoder, x).view(b, m, -1, 2)


def repeat_samples(batch: TrajectoryBatch, source: Tensor, plan_shift: float = 3.0) -> TrajectoryBatch:
    """A batch whose sample j is a copy of `batch` sample source[j] with its neighbours, as when
    several egos select one target row; copies after the first get a shifted plan."""
    counts = torch.bincount(batch.nbr_sample, minlength=batch.batch_size)
    starts = torch.cumsum(counts, 0) - counts
    nbr_index = torch.cat([starts[s] + torch.arange(counts[s]) for s in source.tolist()])
    nbr_sample = torch.cat([torch.full((int(counts[s]),), j) for j, s in enumerate(source.tolist())])
    seen: set[int] = set()
    shift = []
    for s in source.tolist():
        shift.append(plan_shift if s in seen else 0.0)
        seen.add(s)
    values = {}
    for name in TrajectoryBatch.__dataclass_fields__:
        tensor = getattr(batch, name)
        values[name] = tensor[nbr_index] if name.startswith("nbr_") else tensor[source]
    values["nbr_sample"] = nbr_sample
    values["plan"] = values["plan"] + torch.tensor(shift).view(-1, 1, 1)
    values["ego_id"] = values["ego_id"] + torch.arange(source.numel())
    return TrajectoryBatch(**values)
