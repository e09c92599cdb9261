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

import os
import platform

# The same bytes on every x86-64 CPU: torch, MKL, OpenBLAS and numpy each pick their SIMD
# kernels for the CPU at hand, and an AVX-512 kernel rounds (sums in another order) unlike
# an AVX2 one, so a SAC expert trained on one CPU differs from the same run on another.
# Every one of them is held to AVX2 here, before any of them is loaded (stage notebooks
# inherit it); a variable already set wins. Measured in session 8: on an AVX2-only CPU
# these change no byte, while ATen's `default` or MKL's `COMPATIBLE` kernels do.
CPU_KERNELS = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}
if platform.machine() in ("x86_64", "AMD64"):
    for _name, _value in CPU_KERNELS.items():
        os.environ.setdefault(_name, _value)

__version__ = "0.1.0"
