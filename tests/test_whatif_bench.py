"""`epn-bench whatif`: the workload and the JSON keys (timings are printed, never asserted)."""

import torch

from epn_lightning.benchmarks.whatif import candidate_plans, run_whatif_benchmark, synthetic_scene
from epn_lightning.models import TrajectoryModule
from epn_lightning.predict import Predictor


def test_whatif_keys_and_workload() -> None:
    scene = synthetic_scene()
    assert scene.num_targets == 8 and scene.batch.nbr_hist.shape[0] == 8 * 15
    plans = candidate_plans(scene, 3)
    torch.testing.assert_close(
        plans[:, :, 0] - scene.ego_future[:, 0],
        torch.tensor([[-2.0], [0.0], [2.0]], dtype=torch.float64).expand(3, 25),
    )
    figures = run_whatif_benchmark(device="cpu", iterations=1, warmup=0, plan_counts=(1, 2))
    for count in (1, 2):
        row = figures[f"plans_{count}"]
        assert {"shared_p50_ms", "naive_p50_ms", "shared_p95_ms", "naive_over_shared"} <= set(row)
    out = Predictor(TrajectoryModule("epn").eval()).predict(scene, plans, seed=0)
    assert out.trajectories.shape == (3, 8, 6, 25, 2)


def test_net_settings_reach_the_benchmarked_module() -> None:
    """`--net KEY=VALUE` reads the value as YAML; the module is built with the settings, which it
    checks (an unknown choice is refused, naming the key); a text without `=` is refused."""
    import argparse

    import pytest

    from epn_lightning.bench import net_setting
    from epn_lightning.errors import ConfigValueError

    assert net_setting("plan_conditioning=time_causal") == ("plan_conditioning", "time_causal")
    assert net_setting("newell_reaction_fixed=true") == ("newell_reaction_fixed", True)
    assert net_setting("newell_spacing_m=10") == ("newell_spacing_m", 10)
    with pytest.raises(argparse.ArgumentTypeError, match="expected KEY=VALUE"):
        net_setting("time_causal")
    net = {"plan_conditioning": "time_causal", "plan_gain_signal": "both"}
    figures = run_whatif_benchmark(device="cpu", iterations=1, warmup=0, plan_counts=(1,), net=net)
    assert figures["net"] == net and figures["plans_1"]["shared_p50_ms"] > 0
    with pytest.raises(ConfigValueError, match=r"model\.net\.plan_gain_signal"):
        run_whatif_benchmark(
            device="cpu", iterations=1, warmup=0, plan_counts=(1,), net={"plan_gain_signal": "idm"}
        )
