"""model.net.plan_gain: the learned gain on the ego's deviation, added to the trajectory prior."""

import pytest
import torch

from epn_lightning.models.module import TrajectoryModule
from epn_lightning.models.plan.frames import ego_deviation
from epn_lightning.models.plan.gain import PlanGain, delayed
from epn_lightning.testing import synthetic_batch
from tests.net_settings import LEARNT_GAIN


def braking_plan(steps: int = 25) -> torch.Tensor:
    """An ego at 5 m per step that loses 0.5 m per step from its second step: (1, steps, 2)."""
    h = torch.arange(steps, dtype=torch.float32)
    gaps = torch.cat([torch.zeros(1), (5.0 - 0.5 * h[:-1]).clamp(min=0)])  # (steps,)
    return torch.stack([torch.full((steps,), 1.0), 10.0 + gaps.cumsum(0)], dim=-1).unsqueeze(0)


def set_gains(gain: PlanGain, now: float, later: float) -> None:
    """Constant gains: weights 0, the bias `now` for d(h) and `later` for d(h - delay)."""
    last = gain.gains[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias[: gain.future_steps] = now
        last.bias[gain.future_steps :] = later


def test_delayed_shifts_right_and_pads_with_zeros() -> None:
    series = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    assert delayed(series, 2).tolist() == [[0.0, 0.0, 1.0, 2.0]]
    assert delayed(series, 0).tolist() == series.tolist()


def test_the_gain_starts_at_zero_and_adds_the_weighted_deviation_longitudinally() -> None:
    """d = 0, 0, -0.5, -1.5, -3, ... (the braking plan's lost metres); with gains 0.5 now and
    0.25 two steps later the addition is 0, 0, -0.25, -0.75, -1.5 - 0.125, ...; laterally 0."""
    plan = braking_plan()
    gain = PlanGain(enc_size=4, future_steps=25, delay_steps=2, hidden=8, slope=0.1)
    enc = torch.randn(1, 4)
    assert torch.equal(gain(enc, plan), torch.zeros(1, 1, 25, 2))
    set_gains(gain, now=0.5, later=0.25)
    added = gain(enc, plan)[0, 0]  # (25, 2)
    torch.testing.assert_close(added[:5, 1], torch.tensor([0.0, 0.0, -0.25, -0.75, -1.625]))
    assert torch.all(added[:, 0] == 0.0)
    keeping = plan.clone()
    keeping[0, :, 1] = 10.0 + 5.0 * torch.arange(25)  # an ego that keeps its speed: nothing added
    torch.testing.assert_close(gain(enc, keeping), torch.zeros(1, 1, 25, 2))


def test_the_module_adds_the_gain_to_the_prior_under_every_plan() -> None:
    """head_inputs' prior = the rule's prior + g * d of the scaled plan (d by hand), and a braking
    plan moves the prior by g times the change of d."""
    batch = synthetic_batch(8, 3, seed=4)
    model = TrajectoryModule("epn_paper", net={"plan_gain": True, "newell_delay_s": 0.4})  # 2 steps at 5 Hz
    assert model.network.plan.gain is not None and model.network.plan.gain.delay_steps == 2
    set_gains(model.network.plan.gain, now=0.5, later=0.0)
    scaled = model.network.scaled(batch)
    rule = model.network.trajectory_prior(scaled)  # (B, 1, T, 2)
    plan = scaled.plan[..., 1]  # (B, T) longitudinal, network units
    h = torch.arange(25, dtype=torch.float32)
    dev = plan - plan[:, :1] - h * (plan[:, 1:2] - plan[:, :1])  # (B, T)
    prior = model.network.condition(model.network.encode(batch)).prior  # (B, 1, T, 2)
    torch.testing.assert_close(prior[:, 0, :, 1] - rule[:, 0, :, 1], 0.5 * dev)
    torch.testing.assert_close(prior[..., 0], rule[..., 0])
    torch.testing.assert_close(ego_deviation(scaled.plan)[..., 1], dev)


def gain_of(model: TrajectoryModule) -> PlanGain | None:
    """The model's plan gain, or None (also for a rule, which has no plan path)."""
    plan = model.network.plan
    return None if plan is None else plan.gain


@pytest.mark.parametrize("variant", ["epn", "pcs_lstm_vam", "epn_no_plan", "cs_lstm", "lane_keeping"])
def test_only_learned_variants_with_the_plan_input_have_the_gain(variant: str) -> None:
    """The gain is on under experiment=learnt_gain's settings (off by default); a variant without
    the plan input or without an encoder ignores it, so its prior and parameters are those of
    plan_gain=false."""
    model = TrajectoryModule(variant, net=LEARNT_GAIN)
    plain = TrajectoryModule(variant, net={**LEARNT_GAIN, "plan_gain": False, "plan_conditioning": "causal"})
    has_plan = model.spec.use_plan and model.network.encoder is not None
    assert (gain_of(model) is not None) == has_plan and gain_of(plain) is None
    extra = set(model.state_dict()) - set(plain.state_dict())
    assert extra == (
        {f"network.plan.gain.gains.{i}.{p}" for i in (0, 2) for p in ("weight", "bias")}
        if has_plan
        else set()
    )
