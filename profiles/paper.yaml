# The paper's scale (App. C.2): 5 seeds, |D_tar| = 5e5 transitions, every task.
# Needs a GPU machine and days of compute for the MuJoCo / robosuite stages.
gridworld:
  n_inits: 200
study:
  tasks: [reacher-3joints, reacher-4joints, reacher-5joints, reacher-6joints,
          halfcheetah-3legs, walker-head, halfcheetah-stand,
          panda-iiwa-lift, panda-iiwa-door, panda-iiwa-nutassemblyround, panda-stack-pickplace]
  seeds: 5
data:
  transitions: 500000
