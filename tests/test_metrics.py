"""Trajectory selection and torchmetrics displacement metrics, against hand-computed values."""

import math

import pytest
import torch

from epn_lightning import units
from epn_lightning.metrics import (
    ADE,
    FDE,
    RMSE,
    EndpointSpread,
    MissRate,
    SampleCount,
    protocol_label,
    select_batch,
    select_trajectory,
    trajectory_metrics,
)
from epn_lightning.metrics.selection import ade_upto, fde_at, pointwise_errors

T = 25  # future steps at 5 Hz


def approx(expected: float, rel: float = 1e-5):
    """float32 coordinates of ~150 m carry ~1e-5 m of rounding."""
    return pytest.approx(expected, rel=rel, abs=1e-6)


def offset_track(offsets: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """target (T, 2) displaced by per-step offsets (T, 2)."""
    return target + offsets


def straight_target() -> torch.Tensor:
    """(T, 2): 30 m/s straight ahead, 6 m per 0.2 s step."""
    return torch.stack([torch.zeros(T), 6.0 * torch.arange(1, T + 1)], dim=-1)


def two_rule_sample() -> tuple[torch.Tensor, torch.Tensor]:
    """One sample, K = 2: mode 0 errs 1 m everywhere but 10 m at the last step
    (ADE 34/25 = 1.36, FDE 10); mode 1 errs 1.5 m (0.9, 1.2) everywhere (ADE = FDE = 1.5)."""
    target = straight_target()
    off0 = torch.zeros(T, 2)
    off0[:, 0] = 1.0
    off0[-1] = torch.tensor([6.0, 8.0])
    off1 = torch.tensor([0.9, 1.2]).expand(T, 2)
    pred = torch.stack([target + off0, target + off1])[None]  # (1, 2, T, 2)
    return pred, target[None]


def as_floats(values: dict) -> dict[str, float]:
    return {k: float(v) for k, v in values.items()}


def test_best_of_k_ade_and_fde_rules_pick_different_modes() -> None:
    pred, target = two_rule_sample()
    by_ade = select_trajectory(pred, target, rule="ade")
    by_fde = select_trajectory(pred, target, rule="fde")
    assert by_ade.shape == (1, T, 2)
    assert torch.equal(by_ade[0], pred[0, 0])
    assert torch.equal(by_fde[0], pred[0, 1])


def test_collection_values_under_both_rules() -> None:
    pred, target = two_rule_sample()
    ade_rule = trajectory_metrics(rule="ade")
    ade_rule.update(pred, target)
    got = as_floats(ade_rule.compute())
    for h in (1, 2, 3, 4):
        assert got[f"rmse_{h}s"] == approx(1.0)
        assert got[f"fde_{h}s"] == approx(1.0)
        assert got[f"ade_{h}s"] == approx(1.0)
    assert got["rmse_5s"] == approx(10.0)
    assert got["fde_5s"] == approx(10.0)
    assert got["ade_5s"] == approx(34 / 25)
    assert got["miss_rate"] == approx(1.0)
    assert got["samples"] == 1

    fde_rule = trajectory_metrics(rule="fde")
    fde_rule.update(pred, target)
    got = as_floats(fde_rule.compute())
    for h in units.HORIZONS_S:
        assert got[f"rmse_{h}s"] == approx(1.5)
        assert got[f"ade_{h}s"] == approx(1.5)
        assert got[f"fde_{h}s"] == approx(1.5)
    assert got["miss_rate"] == approx(0.0)


def test_collection_keys() -> None:
    keys = set(trajectory_metrics().keys())
    expected = {f"{m}_{h}s" for m in ("rmse", "ade", "fde") for h in range(1, 6)} | {
        "miss_rate",
        "endpoint_spread",
        "samples",
    }
    assert keys == expected
    assert set(trajectory_metrics(prefix="test/").keys(keep_base=False)) == {f"test/{k}" for k in expected}


def test_rmse_is_pooled_and_ade_averages_steps() -> None:
    """Unimodal, two samples with constant errors 3 m (3, 0) and 4 m (0, 4):
    RMSE = sqrt((9 + 16) / 2), ADE = FDE = 3.5; a third sample erring 0.1 (t + 1) m at step t."""
    target = straight_target().expand(2, T, 2)
    pred = target + torch.tensor([[3.0, 0.0], [0.0, 4.0]])[:, None, :]  # (2, T, 2)
    metrics = trajectory_metrics()
    metrics.update(pred, target)
    got = as_floats(metrics.compute())
    assert got["rmse_3s"] == approx(math.sqrt(12.5))
    assert got["ade_3s"] == approx(3.5)
    assert got["fde_5s"] == approx(3.5)
    assert got["miss_rate"] == approx(1.0)
    assert got["samples"] == 2

    ramp = torch.zeros(1, T, 2)
    ramp[0, :, 0] = 0.1 * torch.arange(1, T + 1)
    single = trajectory_metrics()
    single.update(straight_target()[None] + ramp, straight_target()[None])
    got = as_floats(single.compute())
    assert got["ade_1s"] == approx(0.3)  # mean(0.1 .. 0.5)
    assert got["ade_5s"] == approx(1.3)  # mean(0.1 .. 2.5)
    assert got["fde_1s"] == approx(0.5)
    assert got["fde_2s"] == approx(1.0)
    assert got["rmse_5s"] == approx(2.5)
    assert got["miss_rate"] == approx(1.0)


def test_most_likely_uses_probs_not_the_oracle() -> None:
    target = straight_target()[None]  # (1, T, 2)
    offsets = torch.tensor([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])  # errors 0, 5, 10 m
    pred = target[:, None] + offsets[None, :, None, :]  # (1, 3, T, 2)
    probs = torch.tensor([[0.2, 0.7, 0.1]])
    assert torch.equal(select_trajectory(pred, target, probs, protocol="most_likely")[0], pred[0, 1])
    metrics = trajectory_metrics(protocol="most_likely")
    metrics.update(pred, target, probs)
    got = as_floats(metrics.compute())
    assert got["rmse_5s"] == approx(5.0)
    assert got["ade_2s"] == approx(5.0)
    best = trajectory_metrics()
    best.update(pred, target, probs)
    assert float(best.compute()["rmse_5s"]) == approx(0.0)


def test_most_likely_without_probs_raises() -> None:
    target = straight_target()[None]
    pred = target[:, None].expand(1, 3, T, 2)
    with pytest.raises(ValueError, match="needs probs"):
        select_trajectory(pred, target, protocol="most_likely")
    assert select_trajectory(pred[:, :1], target, protocol="most_likely").shape == (1, T, 2)


def test_unimodal_input_is_returned_as_is() -> None:
    target = straight_target()[None]
    pred = target + 1.0
    assert select_trajectory(pred, target) is pred


def test_shape_errors_are_clear() -> None:
    target = straight_target()[None]
    with pytest.raises(ValueError, match="disagree"):
        select_trajectory(torch.zeros(1, 6, T - 1, 2), target)
    with pytest.raises(ValueError, match="probs must be"):
        select_trajectory(torch.zeros(1, 6, T, 2), target, torch.ones(1, 5), protocol="most_likely")
    with pytest.raises(ValueError, match="beyond"):
        RMSE(step=T).update(select_batch(target, target))


def random_batch(n: int, k: int = 6, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    target = torch.randn(n, T, 2, generator=gen).cumsum(1)
    pred = target[:, None] + torch.randn(n, k, T, 2, generator=gen) * 2.0
    probs = torch.rand(n, k, generator=gen).softmax(-1)
    return pred, target, probs


@pytest.mark.parametrize("protocol", ["best_of_k", "most_likely"])
def test_two_halves_equal_one_batch(protocol: str) -> None:
    pred, target, probs = random_batch(10)
    whole = trajectory_metrics(protocol=protocol)
    whole.update(pred, target, probs)
    halves = trajectory_metrics(protocol=protocol)
    halves.update(pred[:4], target[:4], probs[:4])
    halves.update(pred[4:], target[4:], probs[4:])
    a, b = as_floats(whole.compute()), as_floats(halves.compute())
    assert a.keys() == b.keys()
    for key in a:
        assert b[key] == approx(a[key]), key


def test_sum_states_merge_like_ddp() -> None:
    """Two processes' states summed (what dist_reduce_fx='sum' does) give the one-process value."""
    pred, target, _ = random_batch(9, seed=1)
    for cls, kwargs in (
        (RMSE, {"step": 9}),
        (ADE, {"step": 24}),
        (FDE, {"step": 14}),
        (MissRate, {"step": 24}),
    ):
        whole, rank0, rank1 = cls(**kwargs), cls(**kwargs), cls(**kwargs)
        whole.update(select_batch(pred, target))
        rank0.update(select_batch(pred[:5], target[:5]))
        rank1.update(select_batch(pred[5:], target[5:]))
        rank0.merge_state(rank1)
        assert float(rank0.compute()) == approx(float(whole.compute())), cls.__name__


def test_reset_forgets_previous_batches() -> None:
    target = straight_target()[None]
    metrics = trajectory_metrics()
    metrics.update(target + torch.tensor([3.0, 4.0]), target)
    assert float(metrics.compute()["fde_5s"]) == approx(5.0)
    metrics.reset()
    metrics.update(target + torch.tensor([0.6, 0.8]), target)
    got = as_floats(metrics.compute())
    assert got["fde_5s"] == approx(1.0)
    assert got["samples"] == 1
    assert got["miss_rate"] == approx(0.0)


def test_single_metrics_and_custom_threshold() -> None:
    target = straight_target().expand(4, T, 2)
    errs = torch.tensor([0.5, 1.5, 2.5, 3.5])
    pred = target + torch.stack([errs, torch.zeros(4)], -1)[:, None, :]  # (4, T, 2)
    miss = MissRate(step=24, threshold=3.0)
    miss.update(select_batch(pred, target))
    assert float(miss.compute()) == approx(0.25)
    count = SampleCount()
    count.update(select_batch(pred, target))
    count.update(select_batch(pred[:1], target[:1]))
    assert int(count.compute()) == 5
    fde = FDE(step=4)
    fde.update(select_batch(pred, target))
    assert float(fde.compute()) == approx(2.0)


def test_protocol_labels() -> None:
    assert protocol_label("best_of_k", 6, "ade") == "best-of-6 (min ADE)"
    assert protocol_label("best_of_k", 20, "fde") == "best-of-20 (min FDE)"
    assert protocol_label("most_likely", 6, None) == "most likely"
    assert protocol_label("best_of_k", 1, "ade") == "unimodal"
    with pytest.raises(ValueError, match="unknown protocol"):
        protocol_label("oracle", 6, "ade")


def test_endpoint_spread_by_hand() -> None:
    """Sample 1: endpoints (0, 0), (2, 0), (0, 2), (2, 2) -> mean (1, 1), every distance sqrt(2).
    Sample 2: four equal endpoints -> 0. Mean over samples = sqrt(2) / 2; unimodal input -> 0."""
    pred = torch.zeros(2, 4, T, 2)
    pred[0, :, -1] = torch.tensor([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]])
    pred[1, :, -1] = torch.tensor([5.0, 7.0])
    target = torch.zeros(2, T, 2)
    metric = EndpointSpread()
    metric.update(select_batch(pred[:1], target[:1]))
    metric.update(select_batch(pred[1:], target[1:]))
    assert float(metric.compute()) == approx(math.sqrt(2) / 2)
    unimodal = EndpointSpread()
    unimodal.update(select_batch(pred[:, 0], target))
    assert float(unimodal.compute()) == 0.0


def per_metric_reference(
    batches: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]], protocol: str, rule: str
) -> dict[str, float]:
    """The straightforward path the collection replaced: every metric selects on its own."""
    sums: dict[str, float] = {}
    n = 0
    for pred, target, probs in batches:
        for h in units.HORIZONS_S:
            step = units.horizon_step(h)
            errors = pointwise_errors(select_trajectory(pred, target, probs, protocol, rule), target)
            sums[f"rmse_{h}s"] = sums.get(f"rmse_{h}s", 0.0) + float(fde_at(errors, step).square().sum())
            errors = pointwise_errors(select_trajectory(pred, target, probs, protocol, rule), target)
            sums[f"ade_{h}s"] = sums.get(f"ade_{h}s", 0.0) + float(ade_upto(errors, step).sum())
            errors = pointwise_errors(select_trajectory(pred, target, probs, protocol, rule), target)
            sums[f"fde_{h}s"] = sums.get(f"fde_{h}s", 0.0) + float(fde_at(errors, step).sum())
        errors = pointwise_errors(select_trajectory(pred, target, probs, protocol, rule), target)
        sums["miss_rate"] = sums.get("miss_rate", 0.0) + float((errors[:, -1] > units.MISS_THRESHOLD_M).sum())
        n += target.shape[0]
    out = {key: value / n for key, value in sums.items()}
    out.update({key: math.sqrt(value) for key, value in out.items() if key.startswith("rmse")})
    return out


@pytest.mark.parametrize(
    ("protocol", "rule"), [("best_of_k", "ade"), ("best_of_k", "fde"), ("most_likely", "ade")]
)
def test_one_selection_per_batch_equals_the_per_metric_path(protocol: str, rule: str) -> None:
    """Selecting once per batch gives exactly the values of selecting once per metric."""
    batches = [random_batch(7, seed=3), random_batch(5, seed=4)]
    metrics = trajectory_metrics(protocol=protocol, rule=rule)
    for batch in batches:
        metrics.update(*batch)
    got = as_floats(metrics.compute())
    expected = per_metric_reference(batches, protocol, rule)
    for key, value in expected.items():
        assert got[key] == approx(value), key
    assert got["samples"] == 12
