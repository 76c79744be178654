"""A torch.export program of the tensor-level prediction (`epn-export`, export_cli.py).

Inputs (U targets, N neighbours, P plans; target-relative metres as TrajectoryBatch, see
data/batch.py): hist (U, Th, 2), hist_speed, hist_accel (U, Th), nbr_hist (N, Th, 2), nbr_speed,
nbr_accel (N, Th), nbr_valid (N, Th) bool, nbr_sample, nbr_cell (N,) int64, ego_cell (U,) int64,
ego_hist (U, Th, 2) (the ego's positions, relative to each target; causal conditioning reads it),
origin (U, 2) float32 (each target's position at t in the scene's frame), plans (P, Tf, 2)
float32 in the scene's frame, z (U, K, L) latent samples (CVAE variants; others ignore it).
Output: trajectories (P, U, K, Tf, 2) float32 in the scene's frame (`Predictor.predict` returns
the same in float64). `torch.export.load(FILE)` runs it without epn_lightning.
"""

import copy
import warnings
from pathlib import Path

import torch
from torch import Tensor, nn

from epn_lightning.atomic import atomic_write_bytes
from epn_lightning.checkpoints import load_module
from epn_lightning.data.batch import TrajectoryBatch
from epn_lightning.errors import UserError
from epn_lightning.models.decoders import TrajectoryDecoder
from epn_lightning.models.module import TrajectoryModule
from epn_lightning.predict import Scene


class ExportError(UserError, ValueError):
    """A model that cannot be exported."""


INPUT_NAMES: tuple[str, ...] = (
    "hist", "hist_speed", "hist_accel", "nbr_hist", "nbr_speed", "nbr_accel", "nbr_valid",
    "nbr_sample", "nbr_cell", "ego_cell", "ego_hist", "origin", "plans", "z",
)  # fmt: skip


class ScenePrediction(nn.Module):
    """EPNNet.encode + predict on flat tensors (INPUT_NAMES) -> trajectories (P, U, K, Tf, 2) scene frame."""

    def __init__(self, module: TrajectoryModule) -> None:
        super().__init__()
        network = module.network
        if network.encoder is None:
            raise ExportError(
                f"model {module.variant!r}",
                "a learned variant (EPN, PCS-LSTM, CS-LSTM families)",
                found="a rule without parameters",
                hint="the baselines are a few lines of arithmetic (models/baselines.py); run them eagerly",
            )
        if network.prior_reads_plan:
            raise ExportError(
                "model.net.residual_prior",
                "a prior that reads only the target's history (constant_velocity, smoothed, lane_keeping)",
                found="newell",
                hint="that prior needs the target's relation to the ego and the ego's position, "
                "which the exported program does not take; use the eager Predictor",
            )
        self.module = copy.deepcopy(module).eval().requires_grad_(False)  # an inference program
        for decoder in self.module.modules():
            if isinstance(decoder, TrajectoryDecoder):
                decoder.few_sequences = 0  # one code path for every size (the same numbers)

    def forward(
        self,
        hist: Tensor,
        hist_speed: Tensor,
        hist_accel: Tensor,
        nbr_hist: Tensor,
        nbr_speed: Tensor,
        nbr_accel: Tensor,
        nbr_valid: Tensor,
        nbr_sample: Tensor,
        nbr_cell: Tensor,
        ego_cell: Tensor,
        ego_hist: Tensor,
        origin: Tensor,
        plans: Tensor,
        z: Tensor,
    ) -> Tensor:
        u, tf = hist.shape[0], plans.shape[1]
        ids = torch.arange(u, device=hist.device)  # (U,) distinct target rows
        unused = torch.zeros_like(ids)
        future = hist.new_zeros(u, tf, 2)  # (U, Tf, 2) only its shape is read
        batch = TrajectoryBatch(
            hist=hist, hist_speed=hist_speed, hist_accel=hist_accel, fut=future, nbr_hist=nbr_hist,
            nbr_speed=nbr_speed, nbr_accel=nbr_accel, nbr_valid=nbr_valid, nbr_sample=nbr_sample,
            nbr_cell=nbr_cell, plan=future, ego_cell=ego_cell, lat_label=unused, lon_label=unused,
            recording=unused, target_id=ids, ego_id=unused, frame=unused, relation=unused,
            ego_hist=ego_hist, ego_speed=hist_speed[:, -1],
        )  # fmt: skip
        rel = plans.unsqueeze(1) - origin.view(1, -1, 1, 2)  # (P, U, Tf, 2)
        network = self.module.network
        context = network.encode(batch, distinct=True)  # rows (U,): one sample per target
        pred, _ = network.predict(context, rel, z if network.head.samples_endpoints else None)
        return pred + origin.view(1, -1, 1, 1, 2)  # (P, U, K, Tf, 2)


EXPORT_LSTM_WARNING = r"The tensor attributes .*lstm\._flat_weights.* were assigned during export"
"""torch.export's warning about nn.LSTM's weight list (a known, harmless message), filtered by name."""


def export_program(module: TrajectoryModule, example: tuple[Tensor, ...]) -> torch.export.ExportedProgram:
    """torch.export of ScenePrediction with dynamic sizes: targets U, neighbours N, plans P and
    latent samples K (z's second dim) may differ from the example's; T_h, T_f and the latent
    width are fixed by the model."""
    u = torch.export.Dim("targets", min=1, max=4096)
    n = torch.export.Dim("neighbours", min=1, max=1 << 16)
    p = torch.export.Dim("plans", min=1, max=4096)
    k = torch.export.Dim("samples", min=1, max=256)
    shapes = {
        "hist": {0: u}, "hist_speed": {0: u}, "hist_accel": {0: u}, "nbr_hist": {0: n},
        "nbr_speed": {0: n}, "nbr_accel": {0: n}, "nbr_valid": {0: n}, "nbr_sample": {0: n},
        "nbr_cell": {0: n}, "ego_cell": {0: u}, "ego_hist": {0: u}, "origin": {0: u}, "plans": {0: p},
        "z": {0: u, 1: k} if module.network.head.samples_endpoints else {0: u},  # others ignore z
    }  # fmt: skip
    compiled = module.compiled
    module.set_compiled(False)  # traced from the eager steps, not torch.compile's
    try:
        with torch.no_grad(), warnings.catch_warnings():
            # nn.LSTM re-assigns its _flat_weights list while tracing; the program holds the weights
            warnings.filterwarnings("ignore", EXPORT_LSTM_WARNING, UserWarning)
            return torch.export.export(ScenePrediction(module), example, dynamic_shapes=shapes, strict=False)
    finally:
        module.set_compiled(compiled)


def example_inputs(
    scene: Scene, plans: Tensor, z: Tensor | None, module: TrajectoryModule
) -> tuple[Tensor, ...]:
    """INPUT_NAMES tensors of a scene, plans (P, Tf, 2) and z (U, K, L) (zeros where unused)."""
    b = scene.batch
    if z is None:
        head = module.network.head
        latent = head.cvae.latent_dim if head.samples_endpoints else 1
        z = torch.zeros(scene.num_targets, 1, latent)
    origin = scene.origin.float()
    return (
        b.hist, b.hist_speed, b.hist_accel, b.nbr_hist, b.nbr_speed, b.nbr_accel, b.nbr_valid,
        b.nbr_sample, b.nbr_cell, b.ego_cell, b.ego_hist, origin, plans.float(), z,
    )  # fmt: skip


def write_program(ckpt_path: Path, out: Path, plans: int = 16) -> Path:
    """Export `ckpt_path`'s prediction, traced on a synthetic 8-target scene under `plans`
    candidate plans, to `out` (written atomically); returns `out`."""
    from epn_lightning.benchmarks.whatif import candidate_plans, synthetic_scene
    from epn_lightning.predict import Predictor

    module = load_module(ckpt_path, {})
    predictor = Predictor(module)
    scene = synthetic_scene()
    z = predictor.latent_samples(scene.num_targets, seed=0)
    program = export_program(module, example_inputs(scene, candidate_plans(scene, plans), z, module))
    # into the open temporary file: given its path, torch warns that the name lacks .pt2
    return atomic_write_bytes(out, lambda handle: torch.export.save(program, handle))


if __name__ == "__main__":
    from epn_lightning.export_cli import main

    main()
