# conf/model/epn_paper.yaml — EPN conditioned on the plan as the paper does: every target sees the
# ego's plan, the leaders ahead of the ego too (model=epn conditions causally since the
# counterfactual comparison of docs/results.md, "Are the what-if answers causal?"); its plan gain
# reads the ego's deviation only, as the row was measured
defaults: [_base, _self_]
variant: epn_paper
label: "EPN (paper conditioning)"
row: 13  # position in Table 4 and the report tables
inputs: {speed: true, accel: true, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.EndpointHead
  correction: true
protocol: best_of_k
net:
  plan_conditioning: paper  # every target is conditioned on the plan
  plan_gain_signal: deviation  # default both
  reaction_model: newell       # default krauss (unused under deviation)
  plan_gain: true              # default false: the learnt gain on the ego's deviation, as measured
  newell_reaction_fixed: false # default true
  krauss_headroom_mps: 0.0     # default 1.5 (unused without Krauss's reaction)
  reaction_free_path: prior    # default network, which paper conditioning refuses
