# Seconds a stage: what the tests run. Overrides params.yaml.
gridworld:
  n_inits: 20
  steps: 2000
study:
  tasks:
    reacher-3joints: {source: Reacher-obsreward-v0, target: Reacher-3joints-v0}
  seeds: [0]
experts:
  eval_every: 150
  eval_episodes: 2
  checkpoint_every: 150
  sac:
    learning_starts: 100
    buffer_size: 10000
  source_steps: {Reacher-obsreward-v0: 300}
  target_steps: {Reacher-3joints-v0: 300}
data:
  transitions: 2500
  source_transitions: 500
preferences:
  n_pairs: 100
  n_heldout_pairs: 20
target_models:
  dynamics_members: 2
  dynamics_hidden: 32
  dynamics_layers: 2
  dynamics_iterations: 50
  bc_iterations: 50
  batch_size: 32
decoder:
  iterations: 4
  batch_pairs: 4
  dcc_transitions: 64
  checkpoint_every: 2
mpc:
  horizon: 5
  samples: 8
  elites: 2
  iterations: 2
baselines:
  bc_iterations: 20
  sac_gradient_steps: 20
  reward_model_iterations: 10
  reward_model_batch_pairs: 4
evaluation:
  episodes: 2
  validation_episodes: 1
naive_cdpc:
  iterations: 4
  batch_pairs: 4
  checkpoint_every: 2
  source_pairs: 20
cat_tr:
  timesteps: 128
  n_steps: 64
  n_epochs: 1
  batch_size: 32
  checkpoint_every: 64
dcc:
  source_model_iterations: 10
  rounds: 1
  steps_per_round: 4
  checkpoint_every: 4
cmd:
  source_model_iterations: 10
  steps: 8
  checkpoint_every: 4
dcc_check:
  transitions: 300
  source_model_iterations: 10
  dcc_steps_per_round: 4
  cmd_steps: 8
  repair_steps: 4
  eval_episodes: 1
model_noise:          # two conditions: no noise (the evaluation's CDPC) and some
  alphas: [0.0, 0.1]
  seeds: [0]
sweeps:               # two conditions of one sweep (distinct files), one of the other
  planner_noise:
    values: [0.0, 0.1]
    seeds: [0]
    episodes: 2       # two validation episodes: tests/test_sweeps.py checks their seeds
  planner_init_std:
    values: [0.1]
    seeds: [0]
    episodes: 1
data_sweeps:          # one condition of each (every kind of stage once)
  target_size:
    values: [4000]     # 80 episodes: enough for the smoke labels' held-out pairs
    seeds: [0]
  expert_share:
    values: [0.5]
    seeds: [0]
  label_flips:
    values: [0.2]
    seeds: [0]
