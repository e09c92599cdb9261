# Seconds a stage: what the tests run. Overrides params.yaml.
gridworld:
  n_inits: 20
  steps: 2000
study:
  tasks: [reacher-3joints]
  seeds: 1
data:
  transitions: 2000
