"""analysis/plan_residual_probe.py: the probe of a model's residual, by hand."""

import numpy as np
import pytest

from epn_lightning.analysis.plan_residual_probe import main, probe_residuals, to_markdown


def features(n: int, seed: int) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """n followers; the residual is 3 x the first plan feature plus 1 x the first history one."""
    rng = np.random.default_rng(seed)
    hist = np.concatenate([rng.normal(size=(n, 9)), np.ones((n, 1))], axis=1)  # (n, 10)
    plan = rng.normal(size=(n, 2))  # (n, 2)
    residual = 3.0 * plan[:, 0] + hist[:, 0]
    return {"relation": np.zeros(n, dtype=np.int64), "hist": hist, "plan": plan}, residual


def test_a_residual_the_plan_explains_is_removed_by_the_plan_probe() -> None:
    train, train_res = features(400, 0)
    other, other_res = features(200, 1)
    result = probe_residuals(train, train_res, other, other_res)
    assert list(result) == ["follower"]  # no leaders or side targets: no rows
    row = result["follower"]
    assert row["samples"] == 200
    assert row["model"] == pytest.approx(float(np.sqrt(np.mean(other_res**2))))
    assert row["histories"] == pytest.approx(3.0, rel=0.15)  # the plan part (std 3) is left
    assert row["with_plan"] < 1e-9 and row["plan_share"] == pytest.approx(1.0)
    assert "| follower | 200 |" in to_markdown(result, "t")


def test_a_residual_of_the_histories_only_leaves_the_plan_nothing() -> None:
    train, _ = features(400, 0)
    other, _ = features(200, 1)
    result = probe_residuals(train, train["hist"][:, 1] * 2.0, other, other["hist"][:, 1] * 2.0)
    assert result["follower"]["histories"] < 1e-9
    assert result["follower"]["with_plan"] < 1e-9


def test_bad_arguments_are_usage_errors(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--run", str(tmp_path), "--limit", "0"])
    assert stop.value.code == 2 and "--limit: expected an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["--run", str(tmp_path)])
    assert stop.value.code == 2 and "no checkpoints/best-*.ckpt" in capsys.readouterr().err
