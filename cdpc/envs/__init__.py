"""Source and target domains of the paper (see README, "Environments").

Rendering is headless: MUJOCO_GL defaults to EGL (set MUJOCO_GL=osmesa where EGL is
missing). It must be chosen before mujoco is first imported, hence here.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from cdpc.envs.families import make_env, pair, pair_names  # noqa: E402
from cdpc.envs.pairs import ENV_IDS, DomainPair, env_key  # noqa: E402

__all__ = ["ENV_IDS", "DomainPair", "env_key", "make_env", "pair", "pair_names"]
