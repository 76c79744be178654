"""`epn-bench fit --profile`: the phase split of a real `trainer.fit` and its table (timings are
printed, never asserted)."""

from pathlib import Path

import pytest

from epn_lightning.benchmarks.fit import PHASES, format_phase_table, phase_table, run_fit_benchmark


def test_phase_table_by_hand() -> None:
    phases = {name: [1.0, 3.0] for name in PHASES}  # mean 2 ms each, 10 ms per batch
    phases["backward"] = [4.0, 8.0]  # mean 6 ms: 14 ms per batch
    table = phase_table(phases, loader=[0.5, 0.5, 2.0])  # loader mean 1 ms
    assert table["batch"]["mean_ms"] == pytest.approx(14.0)
    assert table["backward"] == pytest.approx({"median_ms": 6.0, "mean_ms": 6.0, "share": 6.0 / 14.0})
    assert table["loader_alone"]["median_ms"] == pytest.approx(0.5)
    assert table["lightning_between_batches"]["mean_ms"] == pytest.approx(2.0 - 1.0)
    assert sum(table[name]["share"] for name in PHASES) == pytest.approx(1.0)
    lines = format_phase_table(table).splitlines()
    assert lines[0].split() == ["phase", "median", "ms", "mean", "ms", "share"]
    assert lines[3].split() == ["backward", "6.00", "6.00", "42.9%"]
    assert lines[-1].split() == ["batch", "14.00", "100.0%"]


def test_a_real_fit_splits_into_phases_that_add_up_to_its_batches(
    shared_cache_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("EPN_CACHE_DIR", str(shared_cache_dir))
    figures = run_fit_benchmark(batches=6, warmup=2, profile=True)
    table = figures["profile"]
    assert set(table) == {*PHASES, "loader_alone", "lightning_between_batches", "batch"}
    assert figures["batches_counted"] == 4 and all(table[name]["mean_ms"] > 0 for name in PHASES)
    assert sum(table[name]["share"] for name in PHASES) == pytest.approx(1.0)
    assert table["forward_loss"]["share"] + table["backward"]["share"] > 0.5  # the model, not the loop
    assert "profile" not in run_fit_benchmark(batches=3, warmup=1)
