"""Breakdown metrics (per axis, manoeuvre class, relation to the ego; lateral oracle), by hand."""

import csv
import io
import json
import math
from pathlib import Path

import pytest
import torch

from epn_lightning.data.relations import FOLLOWER, LEADER, OTHER, SIDE
from epn_lightning.metrics import trajectory_metrics
from epn_lightning.metrics.breakdown import AXES, GROUPS, breakdown_groups
from epn_lightning.report.cli import main
from epn_lightning.report.metrics_json import build_metrics_json, write_metrics_json
from epn_lightning.testpass import summary_values, write_report_files

T = 25
H = ["1s", "2s", "3s", "4s", "5s"]


def approx(expected: float):
    return pytest.approx(expected, rel=1e-5, abs=1e-6)


def two_mode_batch() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Two samples, target at the origin for every step, K = 2 constant offsets per mode:
    sample 0: mode 0 (3, 4) (2-D 5 m), mode 1 (1, 10) (2-D ~10.05 m) -> best-of-2 picks mode 0,
    the lateral oracle mode 1 (|dx| 1 m); sample 1: mode 0 (0, 2), mode 1 (6, 8) -> mode 0 for both."""
    target = torch.zeros(2, T, 2)
    offsets = torch.tensor([[[3.0, 4.0], [1.0, 10.0]], [[0.0, 2.0], [6.0, 8.0]]])  # (B, K, 2)
    pred = offsets[:, :, None, :].expand(2, 2, T, 2).clone()  # (B, K, T, 2)
    groups = breakdown_groups(
        torch.tensor([1, 0]),  # left change, keep
        torch.tensor([0, 1]),  # normal, brake
        torch.tensor([FOLLOWER, SIDE]),
    )
    return pred, target, groups


def test_groups_by_hand() -> None:
    groups = breakdown_groups(torch.tensor([0, 2]), torch.tensor([1, 0]), torch.tensor([LEADER, OTHER]))
    named = {name: groups[:, i].tolist() for i, name in enumerate(GROUPS)}
    assert named["all"] == [True, True]
    assert named["by_maneuver/keep"] == [True, False] and named["by_maneuver/right"] == [False, True]
    assert named["by_maneuver/brake"] == [True, False] and named["by_maneuver/normal"] == [False, True]
    assert named["by_relation/leader"] == [True, False] and named["by_relation/other"] == [False, True]
    assert named["by_relation/follower"] == [False, False]
    assert named["by_maneuver/lane_change"] == [False, True]


def test_breakdown_values_by_hand() -> None:
    pred, target, groups = two_mode_batch()
    metrics = trajectory_metrics(prefix="test/", breakdown=True)
    metrics.update(pred, target, groups=groups)
    got = {k: float(v) for k, v in metrics.breakdown_values().items()}
    b = "test/breakdown"
    # Selected: (3, 4) and (0, 2) at every step.
    assert got[f"{b}/all/samples"] == 2
    assert got[f"{b}/all/2d/rmse_5s"] == approx(math.sqrt((25 + 4) / 2))
    assert got[f"{b}/all/lateral/rmse_3s"] == approx(math.sqrt(9 / 2))
    assert got[f"{b}/all/lateral/ade_5s"] == approx(1.5)
    assert got[f"{b}/all/longitudinal/fde_1s"] == approx(3.0)
    assert got[f"{b}/all/longitudinal/rmse_5s"] == approx(math.sqrt((16 + 4) / 2))
    # The lateral oracle takes sample 0's mode 1 (|dx| = 1) and sample 1's mode 0 (|dx| = 0).
    assert got[f"{b}/all/lateral_oracle/rmse_5s"] == approx(math.sqrt(0.5))
    assert got[f"{b}/all/lateral_oracle/ade_2s"] == approx(0.5)
    # Groups: sample 0 is a left change, normal, follower; sample 1 keep, brake, side.
    assert got[f"{b}/by_maneuver/left/samples"] == 1
    assert got[f"{b}/by_maneuver/left/2d/fde_5s"] == approx(5.0)
    assert got[f"{b}/by_maneuver/left/lateral/rmse_5s"] == approx(3.0)
    assert got[f"{b}/by_maneuver/brake/longitudinal/ade_4s"] == approx(2.0)
    assert got[f"{b}/by_relation/follower/lateral_oracle/fde_5s"] == approx(1.0)
    assert got[f"{b}/by_relation/side/2d/rmse_1s"] == approx(2.0)
    assert got[f"{b}/by_relation/leader/samples"] == 0
    assert math.isnan(got[f"{b}/by_relation/leader/2d/rmse_5s"])
    # The scalar metrics are unchanged and loggable without the breakdown.
    assert "test/breakdown" not in metrics.loggable()
    assert float(metrics.loggable()["test/rmse_5s"].compute()) == approx(math.sqrt(14.5))


def test_breakdown_most_likely_splits_the_chosen_mode() -> None:
    """most likely picks mode 1 of sample 0 (probs): lateral 1, longitudinal 10."""
    pred, target, groups = two_mode_batch()
    probs = torch.tensor([[0.2, 0.8], [0.9, 0.1]])
    metrics = trajectory_metrics(protocol="most_likely", breakdown=True)
    metrics.update(pred, target, probs, groups=groups)
    got = {k: float(v) for k, v in metrics.breakdown_values().items()}
    assert got["breakdown/by_maneuver/left/longitudinal/fde_5s"] == approx(10.0)
    assert got["breakdown/by_maneuver/left/lateral/fde_5s"] == approx(1.0)


def test_breakdown_halves_merge_like_ddp() -> None:
    pred, target, groups = two_mode_batch()
    whole = trajectory_metrics(breakdown=True)
    whole.update(pred, target, groups=groups)
    rank0, rank1 = trajectory_metrics(breakdown=True), trajectory_metrics(breakdown=True)
    rank0.update(pred[:1], target[:1], groups=groups[:1])
    rank1.update(pred[1:], target[1:], groups=groups[1:])
    rank0["breakdown"].merge_state(rank1["breakdown"])
    a, b = whole.breakdown_values(), rank0.breakdown_values()
    for key in a:
        torch.testing.assert_close(a[key], b[key], equal_nan=True, msg=key)


def test_breakdown_needs_groups() -> None:
    pred, target, _ = two_mode_batch()
    with pytest.raises(ValueError, match="groups"):
        trajectory_metrics(breakdown=True).update(pred, target)


def breakdown_payload(lateral_scale: float = 1.0) -> dict:
    """metrics.json of `two_mode_batch` with its lateral offsets times `lateral_scale`."""
    pred, target, groups = two_mode_batch()
    pred[..., 0] *= lateral_scale
    metrics = trajectory_metrics(prefix="test/", breakdown=True)
    metrics.update(pred, target, groups=groups)
    values = {key: value for key, value in metrics.compute().items()}
    values.update(metrics.breakdown_values())
    return build_metrics_json(values, "best_of_k", 2, "ade", "epn", "highd", prefix="test/")


def test_metrics_json_breakdown_block_and_tables(tmp_path: Path) -> None:
    payload = breakdown_payload()
    block = payload["breakdown"]
    assert block["by_axis"]["samples"] == 2
    assert block["by_axis"]["lateral"]["rmse"]["5s"] == approx(math.sqrt(4.5))
    assert block["by_axis"]["longitudinal"]["fde"]["1s"] == approx(3.0)
    assert block["by_maneuver"]["left"]["samples"] == 1
    assert block["by_maneuver"]["left"]["lateral"]["rmse"]["5s"] == approx(3.0)
    assert block["by_maneuver"]["lane_change"]["rmse"]["5s"] == approx(5.0)
    assert block["by_relation"]["leader"] == {
        "samples": 0,
        **{q: dict.fromkeys(H) for q in ("rmse", "ade", "fde")},
        **{axis: {q: dict.fromkeys(H) for q in ("rmse", "ade", "fde")} for axis in AXES[1:]},
    }
    assert block["lateral_oracle"]["label"].startswith("oracle")
    assert block["lateral_oracle"]["rmse"]["5s"] == approx(math.sqrt(0.5))
    written = write_report_files(payload, tmp_path, "EPN")
    assert tmp_path / "breakdown.md" in written and tmp_path / "breakdown.csv" in written
    assert (
        json.loads((tmp_path / "metrics.json").read_text())["breakdown"]["by_relation"]["leader"]["rmse"][
            "5s"
        ]
        is None
    )
    md = (tmp_path / "breakdown.md").read_text()
    assert "| follower | 1 | 5.00 | 3.00 | 4.00 | 1.00 |" in md  # 2-D, lateral, longitudinal, oracle
    records = list(csv.DictReader(io.StringIO((tmp_path / "breakdown.csv").read_text())))
    side = [
        r for r in records if r["group"] == "side" and r["axis"] == "longitudinal" and r["quantity"] == "rmse"
    ]
    assert [float(r["value"]) for r in side] == [2.0] * 5
    flat = summary_values(payload)
    assert flat["test/breakdown/by_relation/follower/lateral/rmse/5s"] == approx(3.0)


def test_sweep_breakdown_mean_and_std_over_seeds(tmp_path: Path) -> None:
    """Two seeds of EPN whose lateral offsets differ by a factor 3: all-samples lateral RMSE at
    5 s sqrt(4.5) and 3 sqrt(4.5) -> mean 2 sqrt(4.5) = 4.24, std sqrt(2) sqrt(4.5) = 3.00."""
    for number, (seed, scale) in enumerate([(1, 1.0), (2, 3.0)]):
        job = tmp_path / f"{number}_epn"
        (job / ".hydra").mkdir(parents=True)
        (job / ".hydra" / "config.yaml").write_text(f"seed: {seed}\nmodel:\n  variant: epn\n")
        write_metrics_json(job / "metrics.json", breakdown_payload(scale))
    assert main([str(tmp_path)]) == 0
    table = (tmp_path / "breakdown.md").read_text()
    row = next(line for line in table.splitlines() if line.startswith("| EPN |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "2"
    assert cells[3] == "4.24 ± 3.00"
    records = list(csv.DictReader(io.StringIO((tmp_path / "breakdown.csv").read_text())))
    follower = next(
        r
        for r in records
        if (r["group"], r["axis"], r["quantity"], r["horizon"]) == ("follower", "lateral", "rmse", "5s")
    )
    assert float(follower["mean"]) == approx(6.0) and float(follower["std"]) == approx(math.sqrt(18))
