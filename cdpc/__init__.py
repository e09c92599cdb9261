"""cdpc: a reproducible study of Cross-Domain RL via Preference Consistency.

Modules, in the order data flows through the study:
  config      parse and validate params.yaml (the only reader of it)
  gridworld   the correspondence identifiability issue (CII) toy of Fig. 1 / App. A
  envs        source/target domain pairs, source rewards as torch functions, state setting
  plots       one figure style for the whole study
  stage       run one pipeline stage: its notebook through papermill
"""

__version__ = "0.1.0"
