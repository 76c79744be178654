"""`Predictor` and `epn-predict` under bad queries: plan CSVs, plan values beyond float32, plan
names, k and query sizes are one `epn-predict: error:` line, exit status 2."""

from pathlib import Path

import numpy as np
import pytest

from epn_lightning.data.datamodule import HighDDataModule
from epn_lightning.data.errors import DataFormatError
from epn_lightning.errors import ConfigValueError, UserError, format_error
from epn_lightning.plans import read_plans_csv
from epn_lightning.predict import MAX_K, Predictor, QueryError, Scene, check_query_size, pick_scene
from epn_lightning.predict_cli import check_k
from tests.run_helpers import run_predict
from tests.test_cli_errors import assert_refused
from tests.test_predict import eval_module
from tests.test_predict_cli import write_mine_plan

HEADER = "plan,step,x_m,y_m\n"


def plan_rows(name: str = "mine", steps: int = 25, **cells: str) -> str:
    """A plan's CSV rows, steps 1..`steps`; `cells` maps 'x_m3' to the raw text of step 3's x_m."""
    rows = []
    for step in range(1, steps + 1):
        x, y = cells.get(f"x_m{step}", "1.5"), cells.get(f"y_m{step}", f"{4.0 * step:.1f}")
        rows.append(f"{name},{cells.get(f'step{step}', step)},{x},{y}\n")
    return "".join(rows)


@pytest.mark.parametrize(
    ("text", "where", "expected"),
    [
        (
            HEADER + plan_rows(x_m3="nan"),
            ", line 4, column x_m",
            "a number finite in float32 (|x| <= 3.4e+38), found 'nan'",
        ),
        (
            HEADER + plan_rows(y_m1="inf"),
            ", line 2, column y_m",
            "a number finite in float32 (|x| <= 3.4e+38), found 'inf'",
        ),
        (
            HEADER + plan_rows(x_m2="1e300"),
            ", line 3, column x_m",
            "a number finite in float32 (|x| <= 3.4e+38), found '1e300'",
        ),
        (
            HEADER + plan_rows(x_m5=""),
            ", line 6, column x_m",
            "a number finite in float32 (|x| <= 3.4e+38), found ''",
        ),
        (
            "plan,step,x_m\n" + "".join(f"a,{s},1.0\n" for s in range(1, 26)),
            ", line 1, column y_m",
            "a column named 'y_m' in the header (plan, step, x_m, y_m), found 'header plan,step,x_m'",
        ),
        (
            HEADER + plan_rows(step7="7.5"),
            ", line 8, column step",
            "each step 1..25 exactly once in plan 'mine' (T_f = 25), found '25 rows, steps 1, 2, 3 .. 25'",
        ),
        (
            HEADER + plan_rows(steps=10),
            "",
            "each step 1..25 exactly once in plan 'mine' (T_f = 25), found '10 rows, steps 1, 2, 3 .. 10'",
        ),
        (HEADER + plan_rows(name=" "), ", line 2, column plan", "a plan name, found ''"),
        ("", ", line 1", "a plans CSV (plan, step, x_m, y_m), found 'an empty file'"),
        (HEADER, ", line 2", "plan rows after the header, found 'no rows'"),
    ],
)
def test_a_bad_plans_csv_is_one_line_naming_line_and_column(
    tmp_path: Path, text: str, where: str, expected: str
) -> None:
    path = tmp_path / "plans.csv"
    path.write_text(text)
    with pytest.raises(DataFormatError) as info:
        read_plans_csv(path, 25)
    assert (
        format_error("epn-predict", info.value) == f"epn-predict: error: {path}{where}: expected {expected}"
    )


def test_a_good_plans_csv_still_reads(tmp_path: Path) -> None:
    path = tmp_path / "plans.csv"
    path.write_text(HEADER + plan_rows("a") + plan_rows("NA"))  # 'NA' is a name, not a missing value
    plans = read_plans_csv(path, 25)
    assert list(plans) == ["a", "NA"] and plans["NA"][2].tolist() == [1.5, 12.0]


@pytest.fixture(scope="module")
def scene(shared_cache_dir: Path) -> Scene:
    dm = HighDDataModule(cache_dir=str(shared_cache_dir))
    dm.setup()
    return Scene.from_arrays(dm.arrays, *pick_scene(dm.arrays, "test"))


def test_plans_are_checked_in_float32(scene: Scene) -> None:
    """The issue's reproduction: 1e300 passed the float64 check and gave NaN predictions."""
    plans = np.zeros((2, 25, 2))
    plans[1, 4, 1] = 1e300
    with pytest.raises(QueryError) as info:
        Predictor(eval_module("epn")).predict(scene, plans, names=["stay", "far"])
    assert str(info.value) == (
        "plans: expected every position finite in float32 (|x| <= 3.4e+38 m), "
        "found 1e+300 in plan 'far', step 5, y_m"
    )


def test_plan_names_must_be_distinct_and_not_empty(scene: Scene) -> None:
    predictor = Predictor(eval_module("epn"))
    plan = np.zeros((25, 2))
    with pytest.raises(
        QueryError, match="plans: expected a non-empty name for each plan, found an empty name for plan 1"
    ):
        predictor.predict(scene, {"a": plan, "": plan})
    with pytest.raises(
        QueryError, match=r"plans: expected distinct plan names, found \['a'\] more than once"
    ):
        predictor.predict(scene, np.stack([plan, plan]), names=["a", "a"])


@pytest.mark.parametrize("k", [0, -3, MAX_K + 1, True])
def test_k_out_of_range_is_refused(scene: Scene, k: int) -> None:
    with pytest.raises(QueryError) as info:
        Predictor(eval_module("epn")).predict(scene, np.zeros((1, 25, 2)), k=k)
    assert (
        str(info.value)
        == f"k: expected null or an integer in 1..1000 (latent samples per target), found {k!r}"
    )
    with pytest.raises(
        ConfigValueError, match=r"config k: expected null \(as trained\) or an integer in 1..1000"
    ):
        check_k(k)
    assert check_k(None) is None and check_k(6) == 6


def test_a_future_horizon_other_than_the_models_is_refused(scene: Scene) -> None:
    with pytest.raises(QueryError) as info:
        Predictor(eval_module("epn", future_steps=20)).predict(scene, np.zeros((1, 20, 2)))
    assert format_error("epn-predict", info.value).splitlines()[0] == (
        "epn-predict: error: scene: expected a scene of the data shape the model was trained on, found "
        "model variant 'epn' was built for other data (future_steps: model 20, scene 25)"
    )


def test_query_size_is_bounded_by_memory() -> None:
    gib = 2**30
    assert check_query_size(3, 8, 6, 25, available=16 * gib) == 3 * 8 * 6 * 25 * 512
    with pytest.raises(QueryError) as info:
        check_query_size(3, 8, 1000, 25, available=int(0.4 * gib))  # 0.29 GiB needed, 0.2 allowed
    assert format_error("epn-predict", info.value) == (
        "epn-predict: error: plans: expected a query that fits in memory (0.20 GiB, half of the memory "
        "available), found 3 plans x 8 targets x k=1000 = 24000 trajectories, about 0.29 GiB\n"
        "epn-predict: hint: ask for fewer plans (at most 2 at k=1000) or a smaller k"
    )


def test_user_errors_of_the_predictor_pickle() -> None:
    import pickle

    error = QueryError("k", "an integer", "0")
    copy = pickle.loads(pickle.dumps(error))
    assert isinstance(copy, UserError) and str(copy) == str(error)


def test_epn_predict_refuses_a_nan_plan_in_one_line(
    tmp_path: Path,
    checkpoint: Path,
    shared_cache_dir: Path,
) -> None:
    own = write_mine_plan(tmp_path / "own.csv")
    own.write_text(own.read_text().replace("6.900000", "nan", 1))
    result = run_predict(tmp_path / "run", checkpoint, shared_cache_dir, "plans=[brake]", f"plans_csv={own}")
    line = assert_refused(result, "epn-predict", str(own))
    assert line == (
        f"epn-predict: error: {own}, line 2, column x_m: expected a number finite in float32 "
        "(|x| <= 3.4e+38), found 'nan'"
    )
