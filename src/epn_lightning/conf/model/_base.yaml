# Shared by every model variant: each conf/model/<variant>.yaml starts with `defaults: [_base, _self_]`.
# Not a model by itself (it names no variant). Sizes: paper §V-B where it gives them, else CS-LSTM / PECNet.
defaults: [_schema, _self_]   # the typed schema (src/epn_lightning/schemas.py): types, keys and values checked
_target_: epn_lightning.models.module.TrajectoryModule
_recursive_: false      # the module builds its head from `head` (a _target_ the head's class) itself
variant: ???            # each conf/model/<variant>.yaml sets these six: what makes the variant
label: ???              # its name in tables and figures
row: ???                # its row in Table 4 and the report tables (paper order, then the baselines)
inputs: ???             # {speed, accel, plan}: the encoded input streams; plan = the ego-plan tensor t_plan
head: ???               # {_target_: epn_lightning.models.heads.<Head>, its own settings}
protocol: ???           # best_of_k | most_likely | unimodal: how the modes are scored
history_steps: ${data.preprocess.history_steps}
future_steps: ${data.preprocess.future_steps}
sample_rate_hz: ${data.preprocess.sample_rate_hz}
grid_rows: ${data.preprocess.grid.rows}
grid_cols: ${data.preprocess.grid.cols}
net:
  embedding: 32           # Linear + LeakyReLU embedding per input stream (position, speed, acceleration)
  encoder_hidden: 64      # LSTM encoder per stream (paper: encoder 64)
  fused_size: 64          # fusion FC output per vehicle = channels of the social tensor t_nei
  dyn_size: 32            # enc_dyn, the target's dynamic vector
  plan_hidden: 64         # ego-plan LSTM = channels of t_plan
  conv1_channels: 64      # social conv 1 (CS-LSTM)
  conv2_channels: 16      # social conv 2 (CS-LSTM)
  conv1_kernel: [3, 3]
  conv2_kernel: [3, 1]
  pool_kernel: [2, 1]     # MP1 and MP2
  pool_padding: [1, 0]
  decoder_hidden: 128     # LSTM decoder (paper: decoder 128)
  end_hidden: [8, 16]     # E_end hidden layers (PECNet)
  end_feature: 16         # E_end output size
  latent_dim: 16          # CVAE latent z
  latent_hidden: [128, 64]   # E_latent hidden layers
  dlatent_hidden: [256, 128] # D_latent hidden layers
  dend_hidden: [256, 128]    # D_end (endpoint correction) hidden layers
  leaky_slope: 0.1        # LeakyReLU negative slope
  cv_residual: true       # decoded displacements are added to a trajectory prior, residual_prior below
                          # (ours); false = plain displacements (paper eqs. 27-28)
  residual_prior: lane_keeping  # what cv_residual adds the decoded output to: lane_keeping (the least-squares
                          # velocity of the last residual_fit_steps points longitudinally; laterally that
                          # velocity decaying with lateral_decay_s) | newell (lane keeping, but a follower, the
                          # ego directly ahead in its lane, repeats the ego's plan newell_delay_s later:
                          # Newell's car-following model; recomputed under every plan; models/plan/newell.py)
                          # | constant_velocity (x_t plus the last step, repeated) | smoothed (the least-squares
                          # velocity, both axes): the earlier defaults, kept so that their checkpoints load.
                          # All ours; cv_residual=false is the paper's form
  residual_fit_steps: 5   # points of that least-squares fit (5 = the last 0.8 s at 5 Hz)
  newell_delay_s: 1.0     # residual_prior=newell, the newell_following rule and the plan gain's second term: the
                          # follower's delay behind the ego (Newell's tau; rounded to whole steps, below the
                          # history length; docs/results.md, "A car-following prior")
  follower_gate_lateral_m: 1.5  # the newell prior and the newell_following / plan_following rules: only a
                          # follower less than this beside the ego at t (m) follows it; one further aside shares
                          # its lane id but is passing or leaving, and keeps lane keeping. null = every follower
                          # (the value is chosen in docs/results.md, "A lateral gate")
  lateral_decay_s: 1.2    # lane_keeping / newell priors: the lateral velocity at t decays with this time constant
                          # (s): x_t + v tau (1 - exp(-h / tau)); 0 = the lateral position held. constant_velocity
                          # and smoothed keep the whole lateral velocity and ignore it (the value is chosen by
                          # analysis/lateral_rules.py; docs/results.md, "A lateral prior")
  plan_fusion: grid       # how the encoded plan enters enc: grid (paper: the plan LSTM state at the ego's cell of
                          # t_plan, conv, max-pool) | grid_direct (also the state itself, concatenated
                          # before enc_dyn; the grid branch stays; models/plan/path.py)
  plan_frame: target      # origin of the plan positions the plan LSTM sees: target (the target at t, paper)
                          # | residual (relative to the target's own trajectory prior, the rule above:
                          # for the ego ahead, the gap the target would keep at its own velocity)
                          # | ego_deviation (the plan minus the ego's constant-velocity extrapolation
                          # from its first planned step: 0 for an ego that keeps its speed, what
                          # only the plan tells; models/plan/frames.py)
  plan_gain: false        # true: the trajectory prior also gets g0[h] d(h) + g1[h] d(h - newell_delay_s) longitudinally:
                          # d the ego's deviation from its own constant velocity (as plan_frame=ego_deviation),
                          # the per-step gains g0, g1 from an MLP of enc (hidden plan_hidden; zero at the start),
                          # learnt end to end (models/plan/gain.py; ours). Only variants with the plan input and
                          # an encoder have it; the others ignore it (docs/results.md, "A learned plan gain").
                          # Under time_causal there is no g0; plan_gain_signal below adds the reaction term.
                          # false (the default since rule Q, docs/results.md, "A braked ego's unseen wish"): the
                          # plan reaches the prediction through newell_reaction_fixed alone (time_causal refuses
                          # false without it: the plan would not reach the prediction); experiment=learnt_gain is
                          # the earlier default. false with plan_conditioning=paper = the paper's model
  plan_gain_cut_in: false # with plan_gain under causal or time_causal: a third term g2[h] c(h - newell_delay_s),
                          # c = 1 from the step by which the plan has entered the target's lane when it was not
                          # there at its first step (a cut-in ahead of the target); a learnt reaction to a lane
                          # change that time_causal's enc cannot see (models/plan/gain.py; ours)
  plan_gain_signal: both  # what the gain's delayed terms read: deviation (d(h - newell_delay_s) above) | newell
                          # (the shift a car-following model, reaction_model below, gives the target under the
                          # plan against under the ego's constant velocity, where the ego is ahead in the
                          # target's lane, so 0 behind a long gap; newell.py, krauss.py; ours) | both (the two
                          # delayed terms, each with its own learnt gain; the default since the safe-speed round,
                          # docs/results.md, "A safe-speed reaction")
  newell_reaction_fixed: true  # add the car-following reaction (reaction_model below) to the prior at gain 1,
                          # outside any learnt gain: a physical reaction the networks correct rather than learn
                          # (variants with the plan input; the default since rule Q; false = the earlier default)
  newell_spacing_m: 7.5   # plan_gain_signal=newell: the spacing Newell's follower keeps to the ego's delayed path
                          # (m, centre to centre: a 5 m car and SUMO's 2.5 m minimum gap); also Krauss's gap at
                          # standstill under reaction_model=krauss
  reaction_model: krauss  # the car-following reaction that plan_gain_signal=newell|both and newell_reaction_fixed
                          # read: krauss (Krauss's safe speed behind the ego's path, one step late: the follower
                          # keeps a headway krauss_tau_s and can stop behind an ego braking at krauss_decel_mps2;
                          # krauss.py; the default since the safe-speed round) | newell (the follower copies the
                          # ego's path newell_delay_s later, newell.py). Under krauss, time_causal's step h reads
                          # the plan up to h - 1 step (ours; docs/results.md, "A safe-speed reaction")
  krauss_tau_s: 1.0       # reaction_model=krauss: the headway the follower keeps (s; SUMO's default tau)
  krauss_decel_mps2: 4.5  # ... the braking it assumes of the ego and uses itself (m/s^2; SUMO's car default)
  krauss_accel_mps2: 2.6  # ... its largest acceleration (m/s^2; SUMO's car default)
  krauss_emergency_mps2: 9.0  # ... its largest braking (m/s^2; SUMO's car emergencyDecel)
  krauss_headroom_mps: 1.5  # ... the speed its free path gains over the target's own path, reached at
                          # krauss_accel_mps2 (m/s; ours: a follower held back would go faster if let; 0 before
                          # rule Q)
  krauss_tau_learnt: false  # ... true: each target's headway is learnt from enc, krauss_tau_s times a factor
                          # within [1/2, 2] that starts at 1 (drivers keep different headways; enc reads no
                          # plan under time_causal; krauss.py; ours)
  reaction_free_path: network  # the path the reacting target would follow if the ego let it, which the reaction
                          # (newell or krauss) holds back: network (the network's own prediction under the ego's
                          # constant velocity, its latent mean for EPN's head, not trained through; time_causal
                          # only, where that prediction does not read the plan; models/plan/path.py; ours; the
                          # default since rule Q) | prior (the target's trajectory prior; required under causal
                          # and paper conditioning)
  plan_conditioning: time_causal  # who is conditioned on the plan: time_causal (the default since the safe-speed
                          # round: a target reacts only once the ego is ahead of it at t and the plan has entered its
                          # lane, decided step by step; enc from the ego's constant velocity, the plan reaching the
                          # prior only through the plan gain's delayed terms: step h reads the plan up to
                          # h - newell_delay_s, or h - 1 step under reaction_model=krauss; ours) | causal (the same
                          # gate over the whole plan; every other target sees the ego's constant-velocity
                          # extrapolation instead, so a what-if plan moves only the vehicles that can react to it;
                          # models/plan/causal.py; ours; experiment=causal) | paper (every target: the paper's
                          # model, model=epn_paper). docs/results.md, "Are the what-if answers causal?"
  position_scale_m: 10.0  # networks see positions / 10 m, predictions are scaled back to metres
  speed_scale_mps: 10.0   # networks see speeds / 10 m/s
  accel_scale_mps2: 1.0   # networks see accelerations / 1 m/s^2
  lateral_classes: 3      # manoeuvre head: keep, left, right
  longitudinal_classes: 2 # manoeuvre head: normal, braking
k: 6                  # endpoint samples per target at validation / test (paper: k = 6)
sigma_t: 1.3          # std of the test-time latent prior N(0, sigma_T^2 I) (PECNet truncation trick)
kl_weight: 0.01      # lambda_KL in MSE(Y, Y_hat) + MSE(G, G_hat) + lambda_KL * KL; losses are in (10 m)^2 units, so 0.01 = the paper's weight 1 on losses in metres
recon_weight: 1.0     # weight of MSE(G, G_bar), the CVAE's reconstruction of its first-stage endpoint, when the
                      # correction stage follows (PECNet's endpoint loss; without correction G_bar = G_hat and
                      # MSE(G, G_hat) already is this term); 0 = the paper's eqs. 29-30 as printed
correction_detach: true   # the correction reads E_end(stop_gradient(G_bar)): its input sends no gradient into
                          # the CVAE (ours); false = one graph
loss_axis_weights: [1.0, 1.0]   # factors on the (lateral, longitudinal) squared errors in every MSE term;
                      # [1, 1] = plain MSE (paper). E.g. [9, 1]: a lateral metre counts like 3
                      # longitudinal ones (the lateral errors are metres, the longitudinal ones tens)
lr: 1.0e-3            # Adam (paper)
selection: ade        # best-of-k rule: ade | fde
compile: false        # true: the decoders' recurrence runs as one torch.compile (inductor) program without autograd
                      # (validation, test, what-if; compiled on the first call, seconds); training stays eager.
                      # docs/results.md, "Speed and memory", says where it pays
baseline:               # the rules without parameters (lane_keeping, newell_following, plan_following); learned models ignore it
  fit_window_s: 1.0       # a target's current velocity: the least-squares slope over this much history (6 positions at 5 Hz)
  idm:                    # plan_following: Intelligent Driver Model (Treiber et al. 2000), textbook motorway values
    max_accel_mps2: 1.0         # a
    comfortable_decel_mps2: 1.5 # b
    min_gap_m: 2.0              # s0, bumper to bumper at standstill
    time_headway_s: 1.5         # T
    exponent: 4.0               # delta
    vehicle_length_m: 5.0       # the ego's length: gap = centre distance - this
    min_desired_speed_mps: 1.0  # desired speed = the follower's current speed, at least this
