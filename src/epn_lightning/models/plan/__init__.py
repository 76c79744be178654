"""The ego's plan inside the model: every way the plan reaches a prediction, in one package.

- `causal.py`: who is conditioned on the plan (`net.plan_conditioning`): every target (paper), or
  only the targets that can react to it (causal; the others see the ego's constant velocity);
- `frames.py`: the frame of the positions the plan LSTM reads (`net.plan_frame`) and the ego's
  deviation from its own constant velocity;
- `gain.py`: the learned gain on that deviation, added to the trajectory prior (`net.plan_gain`);
- `newell.py`: Newell's car-following prior (`net.residual_prior=newell`, the `newell_following`
  rule): a follower repeats the ego's plan a delay later;
- `krauss.py`: Krauss's safe-speed reaction to the plan (`net.reaction_model=krauss`), which the
  gain can read instead of Newell's;
- `path.py`: `PlanPath`, the plan's way into enc and the prior, used by training, evaluation,
  what-if prediction and export alike (models/net.py).

The plan LSTM and the t_plan grid branch are the paper's encoder (models/encoder.py) and keep
their weights there; `PlanPath` decides what they are given. What-if plans themselves (recorded,
brake, lane changes) are made by epn_lightning/plans.py.
"""
