# The paper's scale (App. C.2): 5 seeds, |D_tar| = 5e5 transitions, every task.
# Needs a GPU machine and days of compute for the MuJoCo / robosuite stages.
gridworld:
  n_inits: 200
study:
  tasks:
    reacher-3joints: {source: Reacher-obsreward-v0, target: Reacher-3joints-v0}
    reacher-4joints: {source: Reacher-obsreward-v0, target: Reacher-4joints-v0}
    reacher-5joints: {source: Reacher-obsreward-v0, target: Reacher-5joints-v0}
    reacher-6joints: {source: Reacher-obsreward-v0, target: Reacher-6joints-v0}
    halfcheetah-3legs: {source: HalfCheetah-obsreward-v0, target: HalfCheetah-3legs-v0}
    walker-head: {source: Walker2d-obsreward-v0, target: Walker2d-head-v0}
    halfcheetah-stand: {source: HalfCheetah-obsreward-v0, target: HalfCheetah-stand-v0}
    panda-iiwa-lift: {source: Panda-Lift-v0, target: IIWA-Lift-v0}
    panda-iiwa-door: {source: Panda-Door-v0, target: IIWA-Door-v0}
    panda-iiwa-nutassemblyround: {source: Panda-NutAssemblyRound-v0, target: IIWA-NutAssemblyRound-v0}
    panda-stack-pickplace: {source: Panda-Stack-v0, target: Panda-PickPlaceCan-v0}
  seeds: [0, 1, 2, 3, 4]
experts:
  sac:
    buffer_size: 1000000
  source_steps:
    Reacher-obsreward-v0: 200000
    HalfCheetah-obsreward-v0: 1000000
    Walker2d-obsreward-v0: 1000000
    Panda-Lift-v0: 1000000
    Panda-Door-v0: 1000000
    Panda-NutAssemblyRound-v0: 2000000
    Panda-Stack-v0: 2000000
  target_steps:
    Reacher-3joints-v0: 200000
    Reacher-4joints-v0: 200000
    Reacher-5joints-v0: 200000
    Reacher-6joints-v0: 200000
    HalfCheetah-3legs-v0: 1000000
    HalfCheetah-stand-v0: 1000000
    Walker2d-head-v0: 1000000
    IIWA-Lift-v0: 1000000
    IIWA-Door-v0: 1000000
    IIWA-NutAssemblyRound-v0: 2000000
    Panda-PickPlaceCan-v0: 2000000
data:
  transitions: 500000
  source_transitions: 200000
preferences:
  n_pairs: 10000
  n_heldout_pairs: 1000
target_models:              # the authors' models: 5 x 250 ReLU members, 10,000 steps
  dynamics_hidden: 250
  dynamics_layers: 5
  dynamics_iterations: 10000
  bc_iterations: 10000
decoder:
  dcc_transitions: 4096     # HalfCheetah episodes are 1000 steps: a subsample of each batch
  dcc_form: model           # robosuite's source cannot be set to a decoded observation: one form for all
evaluation:
  episodes: 50
  validation_episodes: 10
cat_tr:
  timesteps: 2000000
  checkpoint_every: 204800
