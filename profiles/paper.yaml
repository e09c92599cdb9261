# The paper's scale (App. C.2): 5 seeds, |D_tar| = 5e5 transitions, every task.
# Needs a GPU machine and days of compute for the MuJoCo / robosuite stages.
gridworld:
  n_inits: 200
study:
  tasks: [reacher-3joints, reacher-4joints, reacher-5joints, reacher-6joints,
          halfcheetah-3legs, walker-head, halfcheetah-stand,
          panda-iiwa-lift, panda-iiwa-door, panda-iiwa-nutassemblyround, panda-stack-pickplace]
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
cat:
  timesteps: 2000000
  checkpoint_every: 204800
