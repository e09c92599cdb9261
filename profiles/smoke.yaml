# Seconds a stage: what the tests run. Overrides params.yaml.
gridworld:
  n_inits: 20
  steps: 2000
study:
  tasks: [reacher-3joints]
  seeds: 1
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
