"""`epn-predict` end to end on the bundled highD-format sample."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_dir

from epn_lightning.hydra_app import CONFIG_DIR
from epn_lightning.plans import read_plans_csv, write_plans_csv
from epn_lightning.predict import PREDICTION_COLUMNS, SceneError
from epn_lightning.predict_cli import run
from tests.run_helpers import PNG_SIGNATURE, run_predict


def config(checkpoint: Path, cache: Path, *overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("predict", [f"ckpt_path={checkpoint}", f"paths.cache_dir={cache}", *overrides])


def write_mine_plan(path: Path) -> Path:
    """A plan CSV at `path` holding plan 'mine': 25 steps at x = 6.9 m, y = 250 m + 4 m per step."""
    write_plans_csv(path, {"mine": np.stack([np.full(25, 6.9), 250.0 + 4.0 * np.arange(1, 26)], -1)})
    return path


def test_epn_predict_writes_every_file(tmp_path: Path, checkpoint: Path, shared_cache_dir: Path) -> None:
    own = write_mine_plan(tmp_path / "own.csv")
    out = tmp_path / "run"
    result = run_predict(out, checkpoint, shared_cache_dir, "plans=[recorded,brake,left]", f"plans_csv={own}")
    assert result.returncode == 0, result.stderr[-3000:]
    said = result.stdout + result.stderr  # Hydra's console log
    assert "auto-picked the test-split scene with the most targets" in said
    summary = json.loads((out / "summary.json").read_text())
    scene = summary["scene"]
    assert scene["auto_picked"] and scene["split"] == "test"
    assert (
        f"scene.recording={scene['recording']} scene.frame={scene['frame']} scene.ego={scene['ego']}" in said
    )
    names = [p["name"] for p in summary["plans"]]
    assert names == ["recorded", "brake", "left", "mine"] and summary["plans"][3]["source"] == str(own)
    u = len(summary["targets"])
    table = pd.read_csv(out / "predictions.csv")
    assert list(table.columns) == list(PREDICTION_COLUMNS) and len(table) == 4 * u * 6 * 25
    assert table["prob"].isna().all() and set(table["plan"]) == set(names)
    shifts = summary["endpoint_shift_5s"]
    assert shifts["reference_plan"] == "recorded"
    for target in summary["targets"]:
        per_plan = shifts[str(target["target_id"])]
        assert per_plan["recorded"] == {"lateral_m": 0.0, "longitudinal_m": 0.0}
        ends = table[(table["target_id"] == target["target_id"]) & (table["step"] == 25)]
        mean = ends.groupby("plan")[["x_m", "y_m"]].mean()
        assert per_plan["brake"]["longitudinal_m"] == pytest.approx(
            mean.loc["brake", "y_m"] - mean.loc["recorded", "y_m"], abs=1e-3
        )
    plans = read_plans_csv(out / "plans.csv", 25)
    assert list(plans) == names
    np.testing.assert_allclose(plans["mine"], read_plans_csv(own, 25)["mine"], atol=1e-6)
    assert plans["recorded"][0, 1] > scene["ego_y_m"]  # the recorded future starts ahead of the ego
    assert (out / "scene.png").read_bytes()[:8] == PNG_SIGNATURE


def test_an_unknown_scene_is_a_clear_error(tmp_path: Path, checkpoint: Path, shared_cache_dir: Path) -> None:
    with pytest.raises(SceneError, match="unknown recording 'x'; the data has"):
        run(
            config(checkpoint, shared_cache_dir, "scene.recording=x", "scene.frame=5", "scene.ego=1"),
            tmp_path,
        )
    with pytest.raises(SceneError, match="nearby frames"):
        run(
            config(checkpoint, shared_cache_dir, "scene.recording=01_upper", "scene.frame=3", "scene.ego=18"),
            tmp_path,
        )
    with pytest.raises(SceneError, match=r"no vehicle 1 in recording '01_upper' .* nearby ids: \[18, 19"):
        run(
            config(checkpoint, shared_cache_dir, "scene.recording=01_upper", "scene.frame=5", "scene.ego=1"),
            tmp_path,
        )
    with pytest.raises(SceneError, match="give both scene.frame and scene.ego"):
        run(config(checkpoint, shared_cache_dir, "scene.frame=5"), tmp_path)
    with pytest.raises(ValueError, match=r"config plans: expected plan rules, one of .*, found 'zigzag'"):
        run(config(checkpoint, shared_cache_dir, "plans=[zigzag]"), tmp_path)
    scene = ("scene.recording=01_upper", "scene.frame=3", "scene.ego=1")
    result = run_predict(tmp_path / "bad", checkpoint, shared_cache_dir, *scene)
    assert (
        result.returncode == 2 and "epn-predict: error: no vehicle 1 in recording '01_upper'" in result.stderr
    )
    assert "Traceback" not in result.stderr
