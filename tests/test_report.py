"""metrics.json, paper tables, figures and the epn-report command, against hand-made inputs."""

import csv
import io
import json
import math
import os
import shutil
import socket
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from epn_lightning.report.cli import main, sweep_settings
from epn_lightning.report.figures import (
    PREDICTIONS_SIZE_PX,
    RMSE_SIZE_PX,
    PredictionExample,
    plot_predictions,
    plot_rmse_over_horizon,
)
from epn_lightning.report.metrics_json import (
    MetricsFileError,
    build_metrics_json,
    read_metrics_json,
    write_metrics_json,
)
from epn_lightning.report.tables import (
    SweepRow,
    ade_fde_table,
    mean_interval,
    paired_table,
    rmse_table,
    seed_table,
    signed,
    table1,
    table4,
    variant_label,
)
from epn_lightning.runs import RUNNING_FILE, write_running_marker

H = ["1s", "2s", "3s", "4s", "5s"]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def payload(rmse, ade, fde, protocol="best-of-6 (min ADE)", model="epn", miss=0.1, samples=100) -> dict:
    return {
        "protocol": protocol,
        "k": 6,
        "selection": "ade",
        "model": model,
        "dataset": "ngsim",
        "rmse": dict(zip(H, rmse, strict=True)),
        "ade": dict(zip(H, ade, strict=True)),
        "fde": dict(zip(H, fde, strict=True)),
        "miss_rate": miss,
        "samples": samples,
    }


EPN = payload(
    [0.384, 0.79, 1.12, 1.56, 2.31], [0.12, 0.281, 0.41, 0.53, 0.69], [0.24, 0.54, 0.76, 1.01, 1.58]
)
PCS = payload(
    [0.55, 1.19, 1.95, 2.90, 4.07],
    [0.20, 0.279, 0.69, 0.98, 1.30],
    [0.196, 0.87, 1.44, 2.13, 2.98],
    protocol="most likely",
    model="pcs_lstm",
)


def rows() -> list[SweepRow]:
    """Deliberately not in paper order."""
    return [
        SweepRow("epn", "EPN", "ok", EPN, None, Path("0")),
        SweepRow("epn_r", "EPN (R)", "failed", None, "CUDA out of memory | retry", Path("1")),
        SweepRow("pcs_lstm", "PCS-LSTM", "ok", PCS, None, Path("2")),
    ]


def md_rows(md: str) -> dict[str, list[str]]:
    """Markdown table body rows keyed by their first cell."""
    out = {}
    for line in md.splitlines():
        if line.startswith("| ") and not line.startswith("| ---"):
            cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
            out[cells[0]] = cells[1:]
    return out


def test_table4_bold_order_failed_and_format() -> None:
    md, csv_text = table4(rows())
    table = md_rows(md)
    assert list(table) == ["Method", "PCS-LSTM", "EPN (R)", "EPN"]
    assert table["Method"] == [*H, "protocol"]
    assert table["EPN"][0] == "**0.38**/**0.12**/0.24"
    assert table["PCS-LSTM"][0] == "0.55/0.20/**0.20**"
    assert table["EPN"][1] == "**0.79**/**0.28**/**0.54**"  # ADE 0.281 and 0.279 both show 0.28
    assert table["PCS-LSTM"][1] == "1.19/**0.28**/0.87"
    assert table["EPN"][4] == "**2.31**/**0.69**/**1.58**"
    assert table["EPN"][5] == "best-of-6 (min ADE)"
    assert table["PCS-LSTM"][5] == "most likely"
    assert table["EPN (R)"][0] == "FAILED: CUDA out of memory \\| retry"
    assert "best-of-k" in md.lower() and "not comparable" in md

    records = list(csv.DictReader(io.StringIO(csv_text)))
    assert [r["variant"] for r in records] == ["pcs_lstm", "epn_r", "epn"]
    assert [r["status"] for r in records] == ["ok", "failed", "ok"]
    assert float(records[2]["rmse_1s"]) == 0.384
    assert float(records[0]["fde_1s"]) == 0.196
    assert records[1]["rmse_1s"] == "" and records[1]["error"] == "CUDA out of memory | retry"
    assert records[0]["protocol"] == "most likely"
    assert {f"{q}_{h}" for q in ("rmse", "ade", "fde") for h in H} <= set(records[0])


def test_table1_models_as_columns() -> None:
    md = table1(rows())
    table = md_rows(md)
    assert table["Prediction duration"] == ["PCS-LSTM", "EPN (R)", "EPN"]
    assert table["1s"] == ["0.55", "FAILED", "**0.38**"]
    assert table["5s"] == ["4.07", "FAILED", "**2.31**"]
    assert table["protocol"] == ["most likely", "—", "best-of-6 (min ADE)"]
    assert "EPN (R): FAILED: CUDA out of memory" in md


def test_single_model_tables() -> None:
    md, csv_text = rmse_table(EPN)
    assert "protocol: best-of-6 (min ADE)" in md.splitlines()[0]
    table = md_rows(md)
    assert table["Prediction duration"] == ["RMSE"]
    assert [table[h][0] for h in H] == ["0.38", "0.79", "1.12", "1.56", "2.31"]
    assert csv_text.splitlines()[:2] == ["horizon,rmse", "1s,0.384"]

    md, csv_text = ade_fde_table(PCS)
    table = md_rows(md)
    assert table["Prediction duration"] == ["ADE/FDE"]
    assert table["1s"] == ["0.20/0.20"] and table["5s"] == ["1.30/2.98"]
    assert "protocol: most likely" in md
    assert csv_text.splitlines()[1] == "1s,0.2,0.196"


def test_variant_labels() -> None:
    assert variant_label("pcs_lstm_vam") == "PCS-LSTM (V+A+M)"
    assert variant_label("EPN (R)") == "EPN (R)"
    assert variant_label("epn-no-plan") == "EPN (no plan)"
    assert variant_label("my_model") == "my_model"


def flat_values(prefix: str = "test/") -> dict:
    values = {
        f"{prefix}{q}_{h}": torch.tensor(v)
        for q in ("rmse", "ade", "fde")
        for h, v in zip(H, EPN[q].values(), strict=True)
    }
    values[f"{prefix}miss_rate"] = torch.tensor(0.25)
    values[f"{prefix}samples"] = torch.tensor(40)
    return values


def test_build_write_read_metrics_json(tmp_path: Path) -> None:
    built = build_metrics_json(flat_values(), "best_of_k", 6, "ade", "epn", "highd")
    assert built["protocol"] == "best-of-6 (min ADE)"
    assert built["k"] == 6 and built["selection"] == "ade"
    assert built["model"] == "epn" and built["dataset"] == "highd"
    assert built["rmse"]["1s"] == pytest.approx(0.384)
    assert built["ade"]["2s"] == pytest.approx(0.281)
    assert built["miss_rate"] == pytest.approx(0.25)
    assert built["samples"] == 40 and isinstance(built["samples"], int)
    assert list(built["fde"]) == H

    path = tmp_path / "out" / "metrics.json"
    write_metrics_json(path, built)
    assert read_metrics_json(path) == built
    assert sorted(p.name for p in path.parent.iterdir()) == ["metrics.json"]

    ml = build_metrics_json(flat_values(""), "most_likely", 6, None, "pcs_lstm", "ngsim")
    assert ml["protocol"] == "most likely" and ml["selection"] is None


def test_build_metrics_json_horizons_and_prefixes() -> None:
    values = {k: v for k, v in flat_values().items() if not k.endswith(("4s", "5s"))}
    short = build_metrics_json(values, "best_of_k", 6, "fde", "epn", "highd")
    assert list(short["rmse"]) == ["1s", "2s", "3s"] and short["selection"] == "fde"
    both = {**flat_values("val/"), **flat_values("test/"), "test/rmse_1s": torch.tensor(9.0)}
    with pytest.raises(ValueError, match="two prefixes"):
        build_metrics_json(both, "best_of_k", 6, "ade", "epn", "highd")
    chosen = build_metrics_json(both, "best_of_k", 6, "ade", "epn", "highd", prefix="test/")
    assert chosen["rmse"]["1s"] == 9.0
    unimodal = build_metrics_json(flat_values(), "best_of_k", 1, "ade", "constant_velocity", "highd")
    assert unimodal["protocol"] == "unimodal" and unimodal["selection"] is None


def test_build_metrics_json_names_missing_key() -> None:
    values = flat_values()
    del values["test/fde_3s"]
    with pytest.raises(KeyError, match="fde_3s"):
        build_metrics_json(values, "best_of_k", 6, "ade", "epn", "highd")


def test_read_metrics_json_errors(tmp_path: Path) -> None:
    broken = dict(EPN)
    del broken["miss_rate"]
    path = tmp_path / "metrics.json"
    path.write_text(json.dumps(broken))
    with pytest.raises(MetricsFileError, match=r"metrics\.json: missing key 'miss_rate'"):
        read_metrics_json(path)
    nested = json.loads(json.dumps(EPN))
    del nested["ade"]["3s"]
    path.write_text(json.dumps(nested))
    with pytest.raises(MetricsFileError, match=r"missing key 'ade\.3s'"):
        read_metrics_json(path)
    path.write_text('{"protocol": ')
    with pytest.raises(MetricsFileError, match=r"metrics\.json: not valid JSON \(line 1"):
        read_metrics_json(path)
    with pytest.raises(MetricsFileError, match="cannot read"):
        read_metrics_json(tmp_path / "absent.json")


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def example(title: str, lateral_end: float) -> PredictionExample:
    t = np.linspace(0.2, 5.0, 25)
    fut = np.stack([lateral_end * t / 5.0, 30.0 * t], -1)  # (Tf, 2)
    hist = np.stack([np.zeros(15), 30.0 * np.linspace(-2.8, 0.0, 15)], -1)  # (Th, 2)
    preds = fut[None] + np.linspace(-0.5, 0.5, 6)[:, None, None]  # (K, Tf, 2)
    plan = fut + np.array([3.5, 10.0])
    return PredictionExample(title, hist, plan, fut, preds, ego_hist=hist + np.array([3.5, 10.0]))


def test_figures_png_and_size(tmp_path: Path) -> None:
    follower = example("follower: recorded and braking plan", 0.0)
    follower.alt_preds, follower.alt_plan = follower.preds - np.array([0.0, 20.0]), follower.plan / 2
    samples = [
        example("left lane change", -3.5),
        example("lane keep", 0.0),
        example("right lane change", 3.5),
        follower,
    ]
    path = plot_predictions(tmp_path / "pred.png", samples)
    assert png_size(path) == PREDICTIONS_SIZE_PX == (1200, 700)
    curve = plot_rmse_over_horizon(
        tmp_path / "rmse.png", {"EPN": [0.38, 0.79, 1.12, 1.56, 2.31]}, [1, 2, 3, 4, 5]
    )
    assert png_size(curve) == RMSE_SIZE_PX
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pred.png", "rmse.png"]
    with pytest.raises(ValueError, match="at least one"):
        plot_predictions(tmp_path / "none.png", [])
    with pytest.raises(ValueError, match="3 values for 5 horizons"):
        plot_rmse_over_horizon(tmp_path / "bad.png", {"EPN": [1, 2, 3]}, [1, 2, 3, 4, 5])


def make_job(sweep: Path, n: int | str, config: str, overrides: str = "[]\n") -> Path:
    job = sweep / str(n)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "config.yaml").write_text(config)
    (job / ".hydra" / "overrides.yaml").write_text(overrides)
    return job


def test_epn_report_on_fake_sweep(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep = tmp_path / "multirun"
    (sweep).mkdir()
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    epn = make_job(sweep, 0, "model:\n  variant: epn\n  hidden: ${oc.env:NOPE}\n")
    write_metrics_json(epn / "metrics.json", EPN)
    pcs = make_job(sweep, 1, "model:\n  name: x\n", "- model=pcs_lstm_v\n- data=ngsim\n")
    write_metrics_json(pcs / "metrics.json", PCS)
    failed = make_job(sweep, "2_epn_r", "model:\n  variant: epn_r\n")
    (failed / "error.txt").write_text("\nRuntimeError: loss is NaN\nsecond line\n")
    traceback = make_job(sweep, "10_cs_lstm", "model:\n  variant: cs_lstm\n")
    (traceback / "error.txt").write_text(
        'Traceback (most recent call last):\n  File "x.py"\nValueError: bad lr\n'
    )
    unfinished = make_job(sweep, "9_epn_no_plan", "model:\n  variant: epn_no_plan\n")
    assert not (unfinished / "metrics.json").exists()

    assert main([str(sweep)]) == 0
    printed = capsys.readouterr().out
    md = (sweep / "table4.md").read_text()
    assert printed == md
    table = md_rows(md)
    pcs_label = "PCS-LSTM (V) (data=ngsim)"  # the only job that overrides data
    assert list(table) == ["Method", pcs_label, "EPN (R)", "EPN", "CS-LSTM", "EPN (no plan)"]
    assert table["EPN"][0] == "**0.38**/**0.12**/0.24"
    assert table[pcs_label][4] == "4.07/1.30/2.98"
    assert table["EPN (R)"][0] == "FAILED: RuntimeError: loss is NaN"
    assert table["CS-LSTM"][0] == "FAILED: ValueError: bad lr"
    assert table["EPN (no plan)"][0] == "FAILED: no metrics.json (the job did not finish)"
    records = list(csv.DictReader(io.StringIO((sweep / "table4.csv").read_text())))
    assert float(records[0]["ade_5s"]) == PCS["ade"]["5s"]
    assert md_rows((sweep / "table1.md").read_text())["1s"] == [
        "0.55",
        "FAILED",
        "**0.38**",
        "FAILED",
        "FAILED",
    ]
    assert png_size(sweep / "rmse_over_horizon.png") == RMSE_SIZE_PX
    assert main([str(sweep), "--strict"]) == 1


def test_epn_report_malformed_metrics_is_a_failed_row(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    job = make_job(tmp_path, 0, "model:\n  variant: epn\n")
    (job / "metrics.json").write_text('{"protocol": "x"}')
    (make_job(tmp_path, 1, "model:\n  variant: pcs_lstm\n") / "FAILED").write_text("")
    assert main([str(tmp_path)]) == 0
    table = md_rows(capsys.readouterr().out)
    assert table["EPN"][0].startswith("FAILED: ") and "missing key 'k'" in table["EPN"][0]
    assert table["PCS-LSTM"][0] == "FAILED: FAILED marker present"
    assert png_size(tmp_path / "rmse_over_horizon.png") == RMSE_SIZE_PX


def test_epn_report_without_jobs_fails_clearly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "notes").mkdir()
    for sweep, reason in ((tmp_path, "found no job directories"), (tmp_path / "absent", "not a directory")):
        with pytest.raises(SystemExit) as exit_info:
            main([str(sweep)])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith(f"epn-report: error: {sweep}: expected ") and reason in err
    assert not (tmp_path / "table4.md").exists()


def test_epn_report_summarises_seeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Two seeds of EPN (RMSE@5s 2.0 and 3.0 -> mean 2.5, sample std sqrt(0.5) = 0.71) and one
    constant-velocity job: per-seed rows in table4, mean ± std rows in seeds.md/csv."""
    for number, (seed, rmse5) in enumerate([(1, 2.0), (2, 3.0)]):
        job = make_job(tmp_path, f"{number}_epn", f"seed: {seed}\nmodel:\n  variant: epn\n")
        values = dict(EPN, rmse={**EPN["rmse"], "5s": rmse5})
        write_metrics_json(job / "metrics.json", values)
    cv = make_job(tmp_path, "2_constant_velocity", "seed: 1\nmodel:\n  variant: constant_velocity\n")
    write_metrics_json(cv / "metrics.json", dict(PCS, model="constant_velocity", protocol="unimodal"))
    assert main([str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert list(md_rows((tmp_path / "table4.md").read_text()))[1:] == [
        "EPN [seed 1]",
        "EPN [seed 2]",
        "Constant velocity",
    ]
    seeds_md = (tmp_path / "seeds.md").read_text()
    assert seeds_md in printed
    table = md_rows(seeds_md)
    assert table["EPN"][0] == "2"
    assert table["EPN"][5] == "**2.50 ± 0.71**"
    assert table["EPN"][1] == "**0.38 ± 0.00**"
    assert table["EPN"][8] == "2.00 (seed 1), 3.00 (seed 2)"
    assert table["Constant velocity"][:2] == ["1", "0.55"]
    records = list(csv.DictReader(io.StringIO((tmp_path / "seeds.csv").read_text())))
    assert records[0]["seeds"] == "1 2"
    assert float(records[0]["rmse_5s_mean"]) == pytest.approx(2.5)
    assert float(records[0]["rmse_5s_std"]) == pytest.approx(math.sqrt(0.5))


def test_sweep_settings_are_the_overrides_that_vary() -> None:
    """Shared overrides, the variant, the seed and hydra.* are not a setting; a key that only some
    jobs set is one."""
    jobs = [
        {"data": "highd", "model": "epn", "seed": "1", "model.kl_weight": "0.1", "hydra.job.chdir": "x"},
        {"data": "highd", "model": "epn_r", "seed": "2", "model.kl_weight": "0.01", "hydra.job.chdir": "y"},
        {"data": "highd", "model": "epn", "seed": "1", "model.kl_weight": "0.1", "trainer.max_epochs": "3"},
    ]
    assert sweep_settings(jobs) == [
        "model.kl_weight=0.1",
        "model.kl_weight=0.01",
        "model.kl_weight=0.1 trainer.max_epochs=3",
    ]
    assert sweep_settings([{"model": "epn", "data": "highd"}] * 2) == ["", ""]
    evaluations = [{"ckpt_path": f"runs/{seed}/best.ckpt", "seed": seed} for seed in ("1", "2")]
    assert sweep_settings(evaluations) == ["", ""]
    assert sweep_settings([]) == []


def test_epn_report_groups_seeds_by_setting(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`model=epn model.correction_detach=true,false seed=1,2`: one seeds.md row per setting
    (RMSE@5s 2.0/3.0 -> 2.50, 4.0/4.0 -> 4.00 ± 0.00) and setting + seed in table4's labels."""
    rmse5 = {("true", 1): 2.0, ("true", 2): 3.0, ("false", 1): 4.0, ("false", 2): 4.0}
    for number, ((detach, seed), value) in enumerate(rmse5.items()):
        overrides = f"- data=highd\n- model=epn\n- model.correction_detach={detach}\n- seed={seed}\n"
        job = make_job(tmp_path, number, f"seed: {seed}\nmodel:\n  variant: epn\n", overrides)
        write_metrics_json(job / "metrics.json", dict(EPN, rmse={**EPN["rmse"], "5s": value}))
    assert main([str(tmp_path)]) == 0
    capsys.readouterr()
    assert list(md_rows((tmp_path / "table4.md").read_text()))[1:] == [
        "EPN (model.correction_detach=true) [seed 1]",
        "EPN (model.correction_detach=true) [seed 2]",
        "EPN (model.correction_detach=false) [seed 1]",
        "EPN (model.correction_detach=false) [seed 2]",
    ]
    table = md_rows((tmp_path / "seeds.md").read_text())
    assert table["EPN (model.correction_detach=true)"][5] == "**2.50 ± 0.71**"
    assert table["EPN (model.correction_detach=false)"][5] == "4.00 ± 0.00"
    records = list(csv.DictReader(io.StringIO((tmp_path / "seeds.csv").read_text())))
    assert [(r["variant"], r["setting"], r["seeds"]) for r in records] == [
        ("epn", "model.correction_detach=true", "1 2"),
        ("epn", "model.correction_detach=false", "1 2"),
    ]
    # paired by seed (4.0 - 2.0, 4.0 - 3.0): mean +1.50; gone again once the seeds no longer pair
    paired = md_rows((tmp_path / "paired.md").read_text())
    row = paired["EPN (model.correction_detach=false) − EPN (model.correction_detach=true)"]
    assert row[:2] == ["2", "+1.50 [-4.85, +7.85]"]
    for job in ("1", "3"):
        shutil.rmtree(tmp_path / job)
    assert main([str(tmp_path)]) == 0
    assert "Paired differences" not in capsys.readouterr().out
    assert not (tmp_path / "paired.md").exists() and not (tmp_path / "seeds.md").exists()


def test_epn_report_over_evaluations_pairs_by_seed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """epn-eval jobs (config `model.variant: from_checkpoint`, one checkpoint each, the training
    seed given) are labelled by metrics.json's model and paired by seed: EPN 2.7/2.8 against
    EPN (R) 2.8/2.85 -> -0.08 on average, lower in 2 of 2."""
    values = {("epn", 1): 2.7, ("epn", 2): 2.8, ("epn_r", 1): 2.8, ("epn_r", 2): 2.85}
    for number, ((variant, seed), value) in enumerate(values.items()):
        overrides = f"- ckpt_path=/runs/{variant}_{seed}/best.ckpt\n- data=highd_sim_eval\n- seed={seed}\n"
        config = f"seed: {seed}\nmodel:\n  variant: from_checkpoint\n"
        job = make_job(tmp_path, number, config, overrides)
        write_metrics_json(job / "metrics.json", dict(EPN, model=variant, rmse={**EPN["rmse"], "5s": value}))
    assert main([str(tmp_path)]) == 0
    assert "EPN − EPN (R)" in capsys.readouterr().out
    assert md_rows((tmp_path / "seeds.md").read_text())["EPN (R)"][0] == "2"
    assert md_rows((tmp_path / "paired.md").read_text())["EPN − EPN (R)"][0::4] == ["2", "2 of 2"]


def test_no_seed_summary_for_single_runs() -> None:
    assert seed_table(rows()) is None
    assert paired_table(rows()) is None


def seeded(variant: str, seed: int, rmse5: float, base: dict = EPN, setting: str = "") -> SweepRow:
    metrics = dict(base, rmse={**base["rmse"], "5s": rmse5})
    return SweepRow(variant, variant, "ok", metrics, None, Path(f"{variant}_{seed}"), seed, setting)


def test_seed_table_lists_runs_in_seed_order() -> None:
    """Jobs collected in name order (seed 1, 42, 5) are listed by seed; mean (3.0+3.2+3.4)/3."""
    runs = [seeded("epn", s, v) for s, v in [(1, 3.0), (42, 3.4), (5, 3.2)]]
    md, csv_text = seed_table(runs)
    assert md_rows(md)["EPN"][:1] == ["3"]
    assert md_rows(md)["EPN"][5] == "**3.20 ± 0.20**"  # the only row, so the best
    assert md_rows(md)["EPN"][-2] == "3.00 (seed 1), 3.20 (seed 5), 3.40 (seed 42)"
    assert list(csv.DictReader(io.StringIO(csv_text)))[0]["seeds"] == "1 5 42"


def test_mean_interval_by_hand() -> None:
    """-0.1, -0.2, -0.15: mean -0.15, sample std 0.05, t(0.975, 2 df) = 4.3027 -> half width
    4.3027 * 0.05 / sqrt(3) = 0.1242."""
    mean, low, high = mean_interval([-0.1, -0.2, -0.15])
    assert mean == pytest.approx(-0.15)
    assert (low, high) == (pytest.approx(-0.15 - 0.12421, abs=1e-4), pytest.approx(-0.15 + 0.12421, abs=1e-4))
    with pytest.raises(ValueError, match="at least 2 values"):
        mean_interval([1.0])
    assert [signed(v) for v in (-0.004, 0.0, -0.005001, 0.126)] == ["+0.00", "+0.00", "-0.01", "+0.13"]


def test_paired_table_by_hand() -> None:
    """EPN (R) seeds 1-3 at RMSE@5s 3.0/3.2/3.4; EPN at 2.9/3.0/3.3 (diffs -0.1/-0.2/-0.1: mean
    -0.133, std 0.0577, half width 4.3027 * 0.0577 / sqrt(3) = 0.143 -> [-0.28, +0.01], not
    separated), and with detach 2.9/3.0/3.25 (diffs -0.1/-0.2/-0.15 -> [-0.27, -0.03], lower).
    PCS-LSTM (most likely) shares the seeds but not the protocol; CS-LSTM shares one seed only;
    EPN's duplicate seed 3 (two jobs) is left out of its pairs."""
    base = [seeded("epn_r", s, v) for s, v in [(1, 3.0), (2, 3.2), (3, 3.4)]]
    epn = [seeded("epn", s, v) for s, v in [(1, 2.9), (2, 3.0), (3, 3.3)]]
    detach = [seeded("epn", s, v, setting="d") for s, v in [(1, 2.9), (2, 3.0), (3, 3.25)]]
    pcs = [seeded("pcs_lstm", s, 4.0 + s, base=PCS) for s in (1, 2, 3)]
    cs = [seeded("cs_lstm", s, 3.0) for s in (3, 4)]
    duplicate = [seeded("epn_no_plan", s, 3.0) for s in (1, 2, 3, 3)]
    md, csv_text = paired_table([*epn, *detach, *pcs, *cs, *duplicate, *base])
    table = md_rows(md)
    assert list(table)[1:] == [
        "EPN − EPN (R)",
        "EPN (d) − EPN (R)",
        "EPN (no plan) − EPN (R)",
        "EPN (d) − EPN",
        "EPN (no plan) − EPN",
        "EPN (no plan) − EPN (d)",
    ]
    assert table["EPN − EPN (R)"] == [
        "3",
        "-0.13 [-0.28, +0.01]",
        "+0.00 [+0.00, +0.00]",
        "+0.00 [+0.00, +0.00]",
        "3 of 3",
        "not separated",
    ]
    assert table["EPN (d) − EPN (R)"][1] == "-0.15 [-0.27, -0.03]"
    assert table["EPN (d) − EPN (R)"][4:] == ["3 of 3", "later lower"]
    # seeds 1 and 2 only: diffs 0 and -0.2, t(0.975, 1 df) = 12.706 -> half width 1.27
    assert table["EPN (no plan) − EPN (R)"][:2] == ["2", "-0.10 [-1.37, +1.17]"]
    records = list(csv.DictReader(io.StringIO(csv_text)))
    first = records[0]
    assert (first["later_variant"], first["earlier_variant"], first["seeds"]) == ("epn", "epn_r", "1 2 3")
    assert float(first["rmse_5s_diff_mean"]) == pytest.approx(-0.4 / 3)
    half_width = 4.302653 * math.sqrt(1 / 300) / math.sqrt(3)
    assert float(first["rmse_5s_diff_high"]) == pytest.approx(-0.4 / 3 + half_width)
    assert records[1]["later_setting"] == "d" and records[1]["rmse_verdict"] == "later lower"


def test_running_and_killed_jobs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A job with a running marker of a live process is RUNNING; one whose process is gone (killed,
    no error.txt) is FAILED with that reason; another host's marker is trusted."""
    done = make_job(tmp_path, "0_epn", "model:\n  variant: epn\n")
    write_metrics_json(done / "metrics.json", EPN)
    live = make_job(tmp_path, "1_epn_r", "model:\n  variant: epn_r\n")
    write_running_marker(live)
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    killed = make_job(tmp_path, "2_pcs_lstm", "model:\n  variant: pcs_lstm\n")
    marker = {"pid": int(gone.stdout), "host": socket.gethostname(), "started": "2026-01-01T00:00:00"}
    (killed / RUNNING_FILE).write_text(json.dumps(marker))
    remote = make_job(tmp_path, "3_cs_lstm", "model:\n  variant: cs_lstm\n")
    (remote / RUNNING_FILE).write_text(json.dumps({**marker, "host": "node-17", "pid": 1}))
    assert main([str(tmp_path)]) == 0
    captured = capsys.readouterr()
    table = md_rows(captured.out)
    assert (
        table["EPN (R)"][0].startswith("RUNNING: since 20")
        and f"process {os.getpid()}" in table["EPN (R)"][0]
    )
    assert table["PCS-LSTM"][0] == (
        f"FAILED: stopped without a result (process {marker['pid']} started 2026-01-01T00:00:00 is gone)"
    )
    assert table["CS-LSTM"][0] == "RUNNING: since 2026-01-01T00:00:00 (process 1 on node-17)"
    assert "1 of 4 jobs failed" in captured.err and "2 of 4 jobs still running" in captured.err
    assert md_rows((tmp_path / "table1.md").read_text())["1s"] == ["FAILED", "RUNNING", "**0.38**", "RUNNING"]
    assert main([str(tmp_path), "--strict"]) == 1
