"""The exported prediction program (epn-export) against the eager Predictor."""

import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch

from epn_lightning.benchmarks.whatif import candidate_plans, synthetic_scene
from epn_lightning.export import INPUT_NAMES, ExportError, ScenePrediction, example_inputs, export_program
from epn_lightning.models import TrajectoryModule
from epn_lightning.predict import Predictor
from tests.net_settings import LEARNT_GAIN


@pytest.mark.parametrize("variant", ["epn", pytest.param("pcs_lstm_vam", marks=pytest.mark.slow)])
def test_exported_program_gives_the_eager_outputs(tmp_path: Path, variant: str) -> None:
    module = TrajectoryModule(variant).eval()
    predictor = Predictor(module)
    scene = synthetic_scene()
    plans = candidate_plans(scene, 3)
    z = predictor.latent_samples(scene.num_targets, seed=4)
    path = tmp_path / "scene.pt2"
    torch.export.save(export_program(module, example_inputs(scene, plans, z, module)), path)
    program = torch.export.load(path).module()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        eager = predictor.predict(scene, plans, seed=4).trajectories
    exported = program(*example_inputs(scene, plans, z, module))
    assert exported.shape == eager.shape
    torch.testing.assert_close(exported.double(), eager, atol=1e-5, rtol=1e-6)  # float32: a few ulps at 100 m
    # the sizes are dynamic: another scene (5 targets, 7 neighbours each), 2 plans, k = 4
    other = synthetic_scene(targets=5, neighbours=7, seed=1)
    other_plans = candidate_plans(other, 2)
    k = 4 if module.network.head.samples_endpoints else None
    other_z = predictor.latent_samples(other.num_targets, k=k, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        eager = predictor.predict(other, other_plans, k=k, seed=2).trajectories
    exported = program(*example_inputs(other, other_plans, other_z, module))
    assert exported.shape == eager.shape == (2, 5, k or 6, 25, 2)
    torch.testing.assert_close(exported.double(), eager, atol=1e-5, rtol=1e-6)  # float32: a few ulps at 100 m
    # torch.export.load needs no epn_lightning: a fresh interpreter without it on the path
    code = (
        "import sys, torch; sys.modules['epn_lightning'] = None; "
        f"p = torch.export.load({str(path)!r}); print(len(p.graph_signature.user_inputs))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == str(len(INPUT_NAMES)), result.stderr[-2000:]


def test_a_rule_without_parameters_is_refused_by_name() -> None:
    module = TrajectoryModule("plan_following").eval()
    scene = synthetic_scene()
    with pytest.raises(ExportError, match="model 'plan_following': expected a learned variant"):
        export_program(module, example_inputs(scene, candidate_plans(scene, 2), None, module))


def test_a_prior_that_reads_the_plan_is_refused() -> None:
    module = TrajectoryModule("epn", net={"residual_prior": "newell"}).eval()
    with pytest.raises(ExportError, match="model.net.residual_prior: expected a prior that reads only"):
        ScenePrediction(module)


CAUSAL_NET = {**LEARNT_GAIN, "plan_conditioning": "causal", "plan_gain_signal": "deviation"}
CONDITIONING_CASES = [
    pytest.param("epn", {}, "time_causal", id="default"),
    pytest.param("epn", CAUSAL_NET, "causal", id="causal", marks=pytest.mark.slow),
    pytest.param("epn_paper", {}, "paper", id="paper", marks=pytest.mark.slow),
    pytest.param("epn", {"plan_gain_cut_in": True}, "time_causal", id="cut_in", marks=pytest.mark.slow),
    pytest.param(
        "epn",
        {"newell_reaction_fixed": True, "reaction_model": "newell"},
        "time_causal",
        id="newell",
        marks=pytest.mark.slow,
    ),
    pytest.param("epn", {"newell_reaction_fixed": True}, "time_causal", id="krauss", marks=pytest.mark.slow),
    pytest.param(  # the network's own path as the free path, and Krauss's headway learnt
        "epn",
        {"reaction_free_path": "network", "krauss_tau_learnt": True},
        "time_causal",
        id="network_free",
        marks=pytest.mark.slow,
    ),
]
"""The default in `make test`; the other conditionings, each one export, in `make test-slow`."""


@pytest.mark.parametrize(("variant", "net", "conditioning"), CONDITIONING_CASES)
def test_the_program_conditions_causally_on_the_ego_history_it_takes(
    variant: str, net: dict[str, object], conditioning: str
) -> None:
    """Time-causal conditioning (the default) reads the ego's history, an input of the program:
    in the benchmark scene some targets react to the plans and some do not, and the program gives
    the eager outputs for both (as causal conditioning, the paper's, model=epn_paper, and
    time_causal with the plan gain's cut-in term, a fixed Newell or Krauss reaction, or the
    network's own path as the reaction's free path do)."""
    from epn_lightning.models.plan.causal import REACTION_GATE_M, reacts_to_plan

    scene = synthetic_scene()
    plans = candidate_plans(scene, 3)
    rel = plans.float().unsqueeze(1) - scene.origin.float().view(1, -1, 1, 2)  # (P, U, Tf, 2)
    reacts = torch.stack([reacts_to_plan(p, scene.batch.ego_hist, REACTION_GATE_M) for p in rel])  # (P, U)
    assert bool(reacts.any()) and not bool(reacts.all())
    module = TrajectoryModule(variant, net=net).eval()
    assert module.net_config.plan_conditioning == conditioning
    if module.network.plan.gain is not None:  # the gain on: three targets see a cut-in under plans 1 and 2
        torch.nn.init.constant_(module.network.plan.gain.gains[-1].bias, -0.1)
    if module.network.plan.headway is not None:  # headways that differ between targets
        torch.nn.init.normal_(module.network.plan.headway.mlp[-1].weight, std=0.5)
    predictor = Predictor(module)
    z = predictor.latent_samples(scene.num_targets, seed=3)
    program = export_program(module, example_inputs(scene, plans, z, module)).module()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        eager = predictor.predict(scene, plans, seed=3).trajectories
    exported = program(*example_inputs(scene, plans, z, module))
    torch.testing.assert_close(exported.double(), eager, atol=1e-5, rtol=1e-6)


@pytest.mark.slow
def test_epn_export_writes_a_program_that_loads(tmp_path: Path, checkpoint: Path) -> None:
    """The console script as a user runs it, from an empty directory: one line naming the file,
    nothing else written, and a program whose inputs are the 14 documented tensors."""
    out = tmp_path / "programs" / "epn.pt2"
    work = tmp_path / "work"
    work.mkdir()
    command = [
        sys.executable,
        "-m",
        "epn_lightning.export_cli",
        f"ckpt_path={checkpoint}",
        f"out={out}",
        "plans=3",
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=work)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == f"wrote {out}"
    assert "Warning" not in result.stderr, result.stderr[-2000:]
    assert not re.search(r"^[WE]\d{4} ", result.stderr, re.M), result.stderr[-2000:]  # torch's log lines
    assert list(work.iterdir()) == [] and sorted(p.name for p in out.parent.iterdir()) == ["epn.pt2"]
    program = torch.export.load(out)
    assert len(program.graph_signature.user_inputs) == len(INPUT_NAMES) == 14


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ("plans=0", "epn-export: error: config plans: expected an integer >= 1"),
        ("ckpt_path=missing.ckpt", "epn-export: error: missing.ckpt"),
    ],
)
def test_epn_export_refuses_in_one_line(
    tmp_path: Path, checkpoint: Path, override: str, expected: str
) -> None:
    args = {"ckpt_path": str(checkpoint), "out": str(tmp_path / "x.pt2"), "plans": "2"}
    key, value = override.split("=", 1)
    args[key] = value
    command = [sys.executable, "-m", "epn_lightning.export_cli", *(f"{k}={v}" for k, v in args.items())]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert result.returncode == 2, result.stderr[-3000:]
    assert result.stderr.startswith(expected) and "Traceback" not in result.stderr
    assert not (tmp_path / "x.pt2").exists()
