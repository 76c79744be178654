"""Checkpoints written before a `model.net` setting existed load with the value they were trained with."""

from pathlib import Path

import pytest
import torch

from epn_lightning.checkpoints import NET_SETTINGS_ADDED, load_module, spec_with_legacy_switches
from epn_lightning.models.module import TrajectoryModule
from tests.net_settings import LEARNT_GAIN


def write_checkpoint(model: TrajectoryModule, path: Path, drop: tuple[str, ...] = ()) -> Path:
    hparams = dict(model.hparams)
    hparams["net"] = {key: value for key, value in dict(hparams["net"]).items() if key not in drop}
    torch.save(
        {"hyper_parameters": hparams, "state_dict": model.state_dict(), "pytorch-lightning_version": "2.5.0"},
        path,
    )
    return path


def test_an_older_newell_checkpoint_keeps_its_held_lateral_ungated_followers_and_no_gain(
    tmp_path: Path,
) -> None:
    """A newell checkpoint without lateral_decay_s, follower_gate_lateral_m and plan_gain was trained
    with the lateral position held, every follower following and no plan gain: it loads so, not
    with today's defaults."""
    trained = TrajectoryModule(
        "epn",
        net={
            **LEARNT_GAIN,
            "residual_prior": "newell",
            "lateral_decay_s": 0.0,
            "plan_gain": False,
            "plan_conditioning": "paper",
        },
    )
    path = write_checkpoint(trained, tmp_path / "old.ckpt", drop=tuple(NET_SETTINGS_ADDED))
    old = load_module(path)
    assert old.network.prior.gate_lateral is None and old.network.plan.gain is None
    assert not old.network.plan.fixed_newell and not old.network.plan.network_free
    assert old.network.prior.lane_keeping.lateral_decay_steps == 0.0
    today = TrajectoryModule("epn", net={"residual_prior": "newell"})
    assert today.network.prior.gate_lateral == pytest.approx(0.15)  # 1.5 m / position_scale_m 10
    assert today.network.prior.lane_keeping.lateral_decay_steps == pytest.approx(6.0)
    assert today.network.plan.gain is None and today.network.plan.fixed_newell  # the reaction alone


def test_a_checkpoint_with_the_settings_keeps_its_own(tmp_path: Path) -> None:
    trained = TrajectoryModule(
        "epn", net={"residual_prior": "newell", "lateral_decay_s": 0.4, "follower_gate_lateral_m": 2.0}
    )
    loaded = load_module(write_checkpoint(trained, tmp_path / "new.ckpt"))
    assert loaded.network.prior.gate_lateral == pytest.approx(0.2)
    assert loaded.network.prior.lane_keeping.lateral_decay_steps == pytest.approx(2.0)
    for name, value in trained.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], value)


def test_a_checkpoint_with_legacy_switches_loads_them_as_its_spec(tmp_path: Path) -> None:
    """`model.switches` (since removed) overrode a variant's inputs, correction and protocol: a
    checkpoint that stored them loads as the model it was, not as its variant's file says."""
    trained = TrajectoryModule(
        "epn",
        inputs={"speed": False, "accel": True, "plan": True},
        head={"_target_": "epn_lightning.models.heads.EndpointHead", "correction": False},
        protocol="most_likely",
    )
    path = tmp_path / "switched.ckpt"
    hparams = {**dict(trained.hparams), "inputs": None, "head": None, "protocol": None}
    hparams["switches"] = {"use_speed": False, "correction": False, "protocol": "most_likely"}
    torch.save(
        {
            "hyper_parameters": hparams,
            "state_dict": trained.state_dict(),
            "pytorch-lightning_version": "2.5.0",
        },
        path,
    )
    loaded = load_module(path)
    assert (loaded.spec.use_speed, loaded.spec.use_accel, loaded.spec.correction) == (False, True, False)
    assert loaded.protocol == "most_likely" and loaded.network.head.correction is None
    for name, value in trained.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], value)
    assert spec_with_legacy_switches({"variant": "epn", "switches": None}) == {}
