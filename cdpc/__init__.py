"""cdpc: a reproducible study of Cross-Domain RL via Preference Consistency.

Modules, in the order data flows through the study:
  config      parse and validate params.yaml (the only reader of it)
  gridworld   the correspondence identifiability issue (CII) toy of Fig. 1 / App. A
  envs        source/target domain pairs, source rewards as torch functions, state setting
  experts     SAC experts (pi_src and the target experts), resumable
  data        datasets, the reward firewall, the preference teacher, rankings
  models      decoder/encoder, ensemble dynamics, BC policy
  losses      L_pref, L_dcc, L_rec, L_total (Eq. 2-5)
  mpc         cross-domain MPC planners over one score-function interface
  plots       one figure style for the whole study
  stage       run one pipeline stage: its notebook through papermill
"""

__version__ = "0.1.0"
