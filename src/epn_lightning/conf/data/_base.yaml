# Shared by every dataset: conf/data/highd.yaml and ngsim.yaml start with `defaults: [_base, _self_]`
# and add the datamodule (_target_) and the name. Not a dataset by itself. Each paper number has
# its one default here; docs/design.md describes the sample protocol these settings shape.
defaults: [_schema, _self_]      # the typed schema (src/epn_lightning/schemas.py): types, keys and values checked
root: null                       # raw data directory; null = the bundled SIMULATED sample (SUMO), not real data
cache_dir: ${paths.cache_dir}    # preprocessed samples, keyed by raw files + every preprocess setting
batch_size: 64                   # paper §V-B
num_workers: 0                   # DataLoader worker processes
pin_memory: false
shuffle_seed: ${oc.select:seed,0}   # training shuffle order = f(seed, epoch): resumed runs match
sampler: group_target            # group_target: a target row's samples (one per ego) in one batch; shuffle: plain shuffle
limit_samples: null              # cap every split at this many samples (deterministic subset), null = all
test_plan: ${oc.select:plan,recorded}   # the ego plan the test split shows the model: the run's `plan` (plans.py)
counterfactual_mix: []           # counterfactual roots (sim/counterfactual.py) whose scenes, in every world,
                                 #   join the training split: plans imposed, with the reactions they caused
counterfactual_repeat: 1         # copies of each such sample per epoch
preprocess:
  history_steps: 15              # T_h: 3 s of history up to and including t at 5 Hz (paper §V-A)
  future_steps: 25               # T_f: 5 s of future, t+0.2 .. t+5 s (paper §V-A)
  sample_rate_hz: 5.0            # downsampling rate (paper §V-A)
  target_area_length_ft: 200.0   # A_tar around the ego, longitudinal (paper §III)
  target_area_width_ft: 35.0     # A_tar around the ego, lateral (paper §III)
  max_targets: 8                 # targets per ego: ahead + behind in its lane, up to 3 per adjacent lane (PiP)
  max_targets_adjacent_lane: 3   # nearest targets kept in each adjacent lane (PiP)
  grid:                          # neighbour grid A_nei centred on the target (paper §III)
    kind: metric                 # metric: cells of cell_length x cell_width; lane: CS-LSTM 13 x 3 (rows=13, cols=3, cell_length_ft=15)
    rows: 25                     # longitudinal cells: 25 x 8 ft = 200 ft (paper §III)
    cols: 5                      # lateral cells: 5 x 7 ft = 35 ft (paper §III)
    cell_length_ft: 8.0          # longitudinal cell size
    cell_width_ft: 7.0           # lateral cell size (unused for kind=lane)
  kinematics: raw                # raw: the reader's speed and acceleration (NGSIM v_Vel / v_Acc; highD
                                 # |(xVelocity, yVelocity)| and acceleration along travel); smoothed:
                                 # Savitzky-Golay on x, y, then differentiate (docs/design.md)
  savgol_window: 15              # Savitzky-Golay window, raw frames (odd), for kinematics=smoothed
  savgol_order: 3                # Savitzky-Golay polynomial order
  lane_change_window_s: 4.0      # lateral manoeuvre label: lane change within +-4 s of t (CS-LSTM)
  brake_ratio: 0.8               # braking label: mean future speed < ratio x mean past speed (CS-LSTM)
  brake_past_s: 3.0              # past window of the braking label
  brake_future_s: 5.0            # future window of the braking label
  split: [0.7, 0.1, 0.2]         # train : val : test by target vehicle id per recording (paper §V-A)
  split_seed: 0                  # seed of the per-recording vehicle permutation
  split_by: vehicle              # vehicle: split by target vehicle id (paper); time: contiguous 7:1:2 time
                                 #   blocks per recording, >= T_h + T_f apart, so no window spans two splits
