"""The output heads: what turns the encoding into trajectories, and what each one is trained on.

Every head is a plain nn.Module with the same small interface, so EPNNet (models/net.py)
composes prior + encoder + plan path + head and holds no per-head branches:

- `loss(inputs) -> (total, parts)`: the training objective in network units (models/scaling.py);
- `predict(inputs, z=None) -> (pred (B, K, T_f, 2) in metres, probs (B, K) or None)`;
- `own_path(enc, prior) -> (B, T_f, 2)`: one central trajectory in network units, the free path
  a plan's reaction may start from (`net.reaction_free_path=network`);
- `num_modes`, `needs_encoder`, `samples_endpoints` (only the CVAE head draws latent samples).

`HeadInputs` carries what a head may read: enc and the trajectory prior (network units), the
batch in network units and in metres (the no-learning rules work in metres).

- EndpointHead (EPN family, paper §IV): CVAE endpoints, the optional correction stage and the
  trajectory decoder; at test k latent samples z ~ N(0, sigma_T^2 I).
- ManeuverHead (PCS-LSTM / CS-LSTM): manoeuvre classifiers and a decoder per manoeuvre.
- RuleHead: the baselines without parameters (constant velocity, lane keeping, plan following).

The formulas are described in docs/design.md; the switches' measured effects in docs/results.md.
"""

from dataclasses import dataclass
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.models.baselines import BASELINE_HEADS, build_baseline
from epn_lightning.models.correction import EndpointCorrection
from epn_lightning.models.cvae import EndpointCVAE, kl_to_standard_normal
from epn_lightning.models.decoders import ManeuverDecoder, TrajectoryDecoder
from epn_lightning.models.settings import HeadSettings, check_model_settings


@dataclass(frozen=True)
class HeadInputs:
    """What a head reads for one batch."""

    enc: Tensor | None  # (B, E) network units; None for heads without the encoder
    prior: Tensor | None  # (B, 1, T_f, 2) what decoded outputs are added to, network units; None for rules
    scaled: TrajectoryBatch | None  # the batch in network units (None under several plans: predict only)
    batch: TrajectoryBatch | None  # the batch in metres (rules read it; None as scaled)


class TrajectoryHead(nn.Module):
    """Base of the heads: the shared loss helper and the sampling settings' defaults."""

    needs_encoder: ClassVar[bool] = True
    samples_endpoints: ClassVar[bool] = False

    def __init__(self, settings: HeadSettings, enc_size: int) -> None:
        super().__init__()
        self.position_scale_m = settings.net.position_scale_m
        weights = [float(w) for w in settings.loss_axis_weights]
        self.register_buffer("axis_weights", torch.tensor(weights), persistent=False)

    @property
    def num_modes(self) -> int:
        raise NotImplementedError

    @property
    def applies_correction(self) -> bool:
        return False

    def axis_mse(self, pred: Tensor, target: Tensor) -> Tensor:
        """MSE with the (lateral, longitudinal) squared errors multiplied by `loss_axis_weights`
        ((1, 1) is F.mse_loss): (..., 2), (..., 2) -> ()."""
        return ((pred - target).square() * self.axis_weights).mean()

    def set_sampling(
        self, k: int | None, sigma_t: float | None, correction: bool | None, owner: str = "this variant"
    ) -> None:
        """Only the CVAE head has sampling settings; others accept only None for each."""
        if k is not None or sigma_t is not None or correction is not None:
            raise ValueError(f"{owner} has no sampling settings (k, sigma_t, correction)")

    def loss(self, inputs: HeadInputs) -> tuple[Tensor, dict[str, Tensor]]:
        raise NotImplementedError

    def predict(self, inputs: HeadInputs, z: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        raise NotImplementedError

    def latent_samples(
        self, num: int, k: int | None, like: Tensor, generator: torch.Generator | None = None
    ) -> Tensor | None:
        """Latent draws (num, K, L) for `predict(z=...)`; None for heads that draw none."""
        return None

    def own_path(self, enc: Tensor, prior: Tensor) -> Tensor:
        """One central trajectory (B, T, 2), network units, from enc (B, E) and the prior
        (B, 1, T, 2); only the learnt heads have one."""
        raise NotImplementedError(f"{type(self).__name__} has no path of its own")


def endpoint_origin(enc: Tensor, prior: Tensor | None) -> Tensor:
    """(B, 2) where the CVAE's endpoints are measured from: the prior's last point (B, 1, T, 2), or 0."""
    return enc.new_zeros(enc.shape[0], 2) if prior is None else prior[:, 0, -1]


class EndpointHead(TrajectoryHead):
    """EPN's head: CVAE endpoints (+ correction), then the trajectory decoder.

    Training decodes one trajectory from the posterior endpoint (z = mu + sigma * eps given the
    true endpoint G); the decoder's gradient flows back into G_hat. Loss = MSE(Y, Y_hat) +
    MSE(G, G_hat) + kl_weight * KL (KL summed over latent dims, averaged over the batch). With the
    correction, + recon_weight * MSE(G, G_bar); `correction_detach` stops the gradient from the
    correction's input E_end(G_bar) into the CVAE. At evaluation k latent samples
    z ~ N(0, sigma_T^2 I), vectorised as B * k rows.
    """

    samples_endpoints = True

    def __init__(self, settings: HeadSettings, enc_size: int, correction: bool = False) -> None:
        super().__init__(settings, enc_size)
        net = settings.net
        self.k = settings.k
        self.sigma_t = settings.sigma_t
        self.kl_weight = settings.kl_weight
        self.recon_weight = settings.recon_weight
        self.correction_detach = settings.correction_detach
        self.cvae = EndpointCVAE(
            enc_size, net.end_hidden, net.end_feature, net.latent_dim, net.latent_hidden, net.dlatent_hidden
        )
        self.correction = (
            EndpointCorrection(enc_size, net.end_feature, net.dend_hidden) if correction else None
        )
        self.correction_on = correction  # set_sampling(correction=False) switches it off
        self.decoder = TrajectoryDecoder(
            enc_size + net.end_feature, net.decoder_hidden, settings.shape.future_steps
        )

    @property
    def num_modes(self) -> int:
        return self.k

    @property
    def applies_correction(self) -> bool:
        """Whether G_hat = G_bar + offset: the head has the stage and it is switched on."""
        return self.correction is not None and self.correction_on

    def set_sampling(
        self, k: int | None, sigma_t: float | None, correction: bool | None, owner: str = "this variant"
    ) -> None:
        """k samples, their latent std, or the correction off / on (None keeps the setting);
        `owner` names the model in the errors."""
        given = {key: value for key, value in (("k", k), ("sigma_t", sigma_t)) if value is not None}
        check_model_settings(given, prefix="sampling")
        if k is not None:
            self.k = int(k)
        if sigma_t is not None:
            self.sigma_t = float(sigma_t)
        if correction is True and self.correction is None:
            raise ValueError(f"correction=true: {owner} has no correction stage")
        if correction is not None:
            self.correction_on = bool(correction)

    def latent_samples(
        self, num: int, k: int | None, like: Tensor, generator: torch.Generator | None = None
    ) -> Tensor:
        return self.cvae.sample_prior(num, k or self.k, self.sigma_t, like, generator)  # (num, K, L)

    def endpoint_outputs(
        self,
        enc: Tensor,
        goal: Tensor | None = None,
        k: int | None = None,
        prior: Tensor | None = None,
        z: Tensor | None = None,
    ) -> dict[str, Tensor]:
        """CVAE endpoints, correction and decoding, network units.

        goal (B, 2) given: one posterior sample (K = 1) plus mu, logvar (B, L); goal None: K = k
        prior samples with std sigma_T, or, when `z` (B, K, L) is given, those latent samples.
        Returns z (B, K, L), g_bar and g_hat (B, K, 2), pred (B, K, T, 2). `prior` (B, 1, T, 2),
        if given, is what the decoder's output is added to (net.cv_residual); the CVAE, the
        correction and E_end then work on endpoints measured from the prior's last point.
        """
        out: dict[str, Tensor] = {}
        b = enc.shape[0]
        origin = endpoint_origin(enc, prior)  # (B, 2)
        if goal is not None:
            out["mu"], out["logvar"] = self.cvae.posterior(enc, goal - origin)  # (B, L) each
            z = self.cvae.reparameterize(out["mu"], out["logvar"]).unsqueeze(1)  # (B, 1, L)
        elif z is None:
            z = self.cvae.sample_prior(b, k or self.k, self.sigma_t, enc)  # (B, K, L)
        g_bar = self.cvae.decode(enc, z)  # (B, K, 2), from origin
        g_hat = g_bar
        if self.applies_correction:
            g_in = g_bar.detach() if self.correction_detach else g_bar  # (B, K, 2)
            g_hat = g_bar + self.correction(enc, self.cvae.encode_endpoint(g_in))  # (B, K, 2)
        traj = self.decoder.forward_modes(enc, self.cvae.encode_endpoint(g_hat))  # (B, K, T, 2)
        origin_k = origin.unsqueeze(1)  # (B, 1, 2)
        out.update(
            z=z,
            g_bar=g_bar + origin_k,
            g_hat=g_hat + origin_k,
            pred=traj + (0.0 if prior is None else prior),
        )
        return out

    def loss(self, inputs: HeadInputs) -> tuple[Tensor, dict[str, Tensor]]:
        fut = inputs.scaled.fut  # (B, T, 2)
        goal = fut[:, -1]  # (B, 2) true endpoint G
        out = self.endpoint_outputs(inputs.enc, goal, prior=inputs.prior)
        parts = {
            "traj_mse": self.axis_mse(out["pred"][:, 0], fut),
            "end_mse": self.axis_mse(out["g_hat"][:, 0], goal),
            "kl": kl_to_standard_normal(out["mu"], out["logvar"]),
        }
        total = parts["traj_mse"] + parts["end_mse"] + self.kl_weight * parts["kl"]
        if self.applies_correction and self.recon_weight:
            parts["recon_mse"] = self.axis_mse(out["g_bar"][:, 0], goal)
            total = total + self.recon_weight * parts["recon_mse"]
        return total, parts

    def predict(self, inputs: HeadInputs, z: Tensor | None = None) -> tuple[Tensor, None]:
        pred = self.endpoint_outputs(inputs.enc, prior=inputs.prior, z=z)["pred"]  # (B, K, T, 2)
        return pred * self.position_scale_m, None

    def own_path(self, enc: Tensor, prior: Tensor) -> Tensor:
        """The trajectory decoded at the latent prior's mean, z = 0."""
        z = enc.new_zeros(enc.shape[0], 1, self.cvae.latent_dim)  # (B, 1, L)
        return self.endpoint_outputs(enc, prior=prior, z=z)["pred"][:, 0]  # (B, T, 2)


class ManeuverHead(TrajectoryHead):
    """PCS-LSTM's head: lateral x longitudinal manoeuvre classes, one decoded trajectory each.

    Training: teacher forcing with the true manoeuvre, loss = MSE + CE(lat) + CE(lon).
    Evaluation: all 6 manoeuvre trajectories, probabilities p_lat * p_lon.
    """

    def __init__(self, settings: HeadSettings, enc_size: int) -> None:
        super().__init__(settings, enc_size)
        net = settings.net
        self.maneuver = ManeuverDecoder(
            enc_size,
            net.decoder_hidden,
            settings.shape.future_steps,
            net.lateral_classes,
            net.longitudinal_classes,
        )

    @property
    def num_modes(self) -> int:
        return self.maneuver.num_modes

    def loss(self, inputs: HeadInputs) -> tuple[Tensor, dict[str, Tensor]]:
        enc, batch = inputs.enc, inputs.scaled
        lat_logits, lon_logits = self.maneuver.classify(enc)
        pred = self.maneuver.decode(enc, batch.lat_label, batch.lon_label) + inputs.prior[:, 0]  # (B, T, 2)
        parts = {
            "traj_mse": F.mse_loss(pred, batch.fut),
            "lat_ce": F.cross_entropy(lat_logits, batch.lat_label),
            "lon_ce": F.cross_entropy(lon_logits, batch.lon_label),
        }
        return parts["traj_mse"] + parts["lat_ce"] + parts["lon_ce"], parts

    def predict(self, inputs: HeadInputs, z: Tensor | None = None) -> tuple[Tensor, Tensor]:
        lat_logits, lon_logits = self.maneuver.classify(inputs.enc)
        pred = self.maneuver.decode_all(inputs.enc) + inputs.prior  # (B, 6, T, 2)
        return pred * self.position_scale_m, self.maneuver.mode_probs(lat_logits, lon_logits)

    def own_path(self, enc: Tensor, prior: Tensor) -> Tensor:
        """The manoeuvres' trajectories weighed by their probabilities."""
        probs = self.maneuver.mode_probs(*self.maneuver.classify(enc))  # (B, 6)
        modes = self.maneuver.decode_all(enc) + prior  # (B, 6, T, 2)
        return (probs[..., None, None] * modes).sum(dim=1)  # (B, T, 2)


class RuleHead(TrajectoryHead):
    """A baseline without parameters (models/baselines.py), in metres, one mode; its loss is the
    trajectory MSE in network units, logged only (nothing trains)."""

    needs_encoder = False

    def __init__(self, settings: HeadSettings, enc_size: int, rule: str = "constant_velocity") -> None:
        super().__init__(settings, enc_size)
        if rule not in BASELINE_HEADS:
            raise ValueError(f"unknown rule {rule!r}; expected one of {BASELINE_HEADS}")
        self.rule = rule
        self.baseline = build_baseline(
            rule,
            settings.shape.future_steps,
            settings.shape.sample_rate_hz,
            settings.baseline,
            settings.net.newell_delay_s,
            settings.net.follower_gate_lateral_m,
        )

    @property
    def num_modes(self) -> int:
        return 1

    def loss(self, inputs: HeadInputs) -> tuple[Tensor, dict[str, Tensor]]:
        scale = self.position_scale_m
        traj = F.mse_loss(self.baseline(inputs.batch)[:, 0] / scale, inputs.batch.fut / scale)
        return traj, {"traj_mse": traj}

    def predict(self, inputs: HeadInputs, z: Tensor | None = None) -> tuple[Tensor, None]:
        return self.baseline(inputs.batch), None  # (B, 1, T, 2) metres


LEGACY_STATE_PREFIXES: tuple[str, ...] = ("cvae.", "correction.", "decoder.", "maneuver.")
"""state_dict prefixes of checkpoints written before the heads were modules: now under `head.`."""
