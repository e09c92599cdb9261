# The default profile: sized for a 2-core laptop CPU. Other profiles (profiles/*.yaml)
# override parts of it; see README "Profiles". Validated by cdpc/config.py.

gridworld:            # the CII toy of Fig. 1 / App. A (stage: gridworld)
  seed: 0
  trajectories: self_avoiding   # self_avoiding: all 12 start-to-goal paths; random: random walks
  n_random_trajectories: 40
  random_horizon: 8
  n_inits: 50         # random initialisations of each learned decoder
  steps: 2000
  lr: 0.05
  init_scale: 1.0
  dcc_weight: 10.0
  marginal_weight: 10.0
  entropy_start: 30.0
  anneal_fraction: 0.7

study:                # the MuJoCo / robosuite stages (added by later stages)
  tasks: [reacher-3joints]
  seeds: 1

data:                 # the target dataset D_tar
  transitions: 50000
  expert_ratio: 0.2
