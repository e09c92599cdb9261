"""Set a MuJoCo env from an observation, and step many observations at once.

Why: the dynamics-cycle loss (Eq. 3) puts the source simulator in a *decoded* state and
steps it. The observation is the state the decoder outputs, so the simulator state must be
recovered from it exactly: writing body positions (as the authors' code did) is overwritten
by the physics on the next step, while writing qpos and qvel is the simulator's true state.

From observation to (qpos, qvel), by family (the layouts of gymnasium's v5 envs):
- HalfCheetah, Walker2d (and their edited targets): obs = qpos[1:], qvel. The x position
  is excluded; nothing in these models depends on it, so it is set to 0. Walker2d's
  observation clips qvel to +-10: a clipped velocity is taken as it is (a state with a
  faster joint cannot be told apart from its clipped twin).
- Reacher (any number of arm joints n): obs = cos q, sin q, target x y, dq, fingertip -
  target. q = atan2(sin, cos), target joints = target x y (their qpos is the target's world
  position in Reacher's model), target velocity 0 (the target never moves). The last two
  numbers are redundant and ignored; they are recomputed from q. The first joint is
  unlimited, so atan2 may return it 2*pi off; nothing depends on that, obs included.

Reacher's fingertip - target is computed at the state itself. Stock Reacher-v5 reports it
at the last Runge-Kutta stage instead (see cdpc.envs.mujoco_envs.ReacherNJointsEnv), so on
the stock env those two numbers differ from env.step's; on this project's Reacher envs they
agree.

Both paths zero MuJoCo's solver warm start, so stepping from a set state does not depend on
the states visited before it: `simulate` then equals `set_state` + `env.step` to round-off.
"""

from __future__ import annotations

import os
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.reacher_v5 import ReacherEnv
from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv
from mujoco import rollout

from cdpc.envs.mujoco_envs import WALKER_VELOCITY_CLIP

_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class PlanarLayout:
    """obs = qpos[1:], clip(qvel): HalfCheetah and Walker2d, stock or edited."""

    nq: int
    nv: int
    velocity_clip: float | None

    @property
    def obs_dim(self) -> int:
        return self.nq - 1 + self.nv

    def to_qpos_qvel(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qpos = np.zeros((len(obs), self.nq))
        qpos[:, 1:] = obs[:, : self.nq - 1]
        return qpos, obs[:, self.nq - 1 :].copy()

    def to_obs(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        if self.velocity_clip is not None:
            qvel = np.clip(qvel, -self.velocity_clip, self.velocity_clip)
        return np.concatenate([qpos[:, 1:], qvel], axis=1)


@dataclass(frozen=True)
class ReacherLayout:
    """Reacher-v5's obs for an n-joint planar arm; see the module docstring."""

    n_joints: int
    arm_root_xy: np.ndarray  # world x y of the first joint
    link_offsets: np.ndarray  # (n, 2): next joint (or fingertip) in each link's frame
    target_origin_xy: np.ndarray  # target world x y minus its joints' qpos (0 in Reacher)

    @property
    def nq(self) -> int:
        return self.n_joints + 2

    @property
    def obs_dim(self) -> int:
        return 3 * self.n_joints + 4

    def to_qpos_qvel(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_joints
        qpos = np.empty((len(obs), n + 2))
        qpos[:, :n] = np.arctan2(obs[:, n : 2 * n], obs[:, :n])
        qpos[:, n:] = obs[:, 2 * n : 2 * n + 2]
        qvel = np.zeros((len(obs), n + 2))
        qvel[:, :n] = obs[:, 2 * n + 2 : 3 * n + 2]
        return qpos, qvel

    def fingertip_xy(self, qpos: np.ndarray) -> np.ndarray:
        heading = np.cumsum(qpos[:, : self.n_joints], axis=1)  # each link's world angle
        cos, sin = np.cos(heading), np.sin(heading)
        dx, dy = self.link_offsets[:, 0], self.link_offsets[:, 1]
        x = self.arm_root_xy[0] + (cos * dx - sin * dy).sum(axis=1)
        y = self.arm_root_xy[1] + (sin * dx + cos * dy).sum(axis=1)
        return np.stack([x, y], axis=1)

    def to_obs(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        n = self.n_joints
        target_xy = self.target_origin_xy + qpos[:, n:]
        return np.concatenate(
            [np.cos(qpos[:, :n]), np.sin(qpos[:, :n]), qpos[:, n:], qvel[:, :n],
             self.fingertip_xy(qpos) - target_xy],
            axis=1,
        )


def _reacher_layout(model: mujoco.MjModel, n_joints: int) -> ReacherLayout:
    chain = [model.body(f"body{i}").id for i in range(n_joints)] + [model.body("fingertip").id]
    offsets = np.array([model.body_pos[child, :2] for child in chain[1:]])
    target = model.body("target").id
    target_qpos0 = model.qpos0[n_joints : n_joints + 2]
    return ReacherLayout(
        n_joints=n_joints,
        arm_root_xy=model.body_pos[chain[0], :2].copy(),
        link_offsets=offsets,
        target_origin_xy=model.body_pos[target, :2] - target_qpos0,
    )


def layout_of(env) -> PlanarLayout | ReacherLayout:
    """The observation layout of a (possibly wrapped) Reacher, HalfCheetah or Walker2d v5 env."""
    base = env.unwrapped
    model = base.model
    if isinstance(base, ReacherEnv):
        return _reacher_layout(model, model.nu)
    if isinstance(base, (HalfCheetahEnv, Walker2dEnv)):
        if not base._exclude_current_positions_from_observation:
            raise ValueError("set_state/simulate expect observations without the x position "
                             "(exclude_current_positions_from_observation=True, the v5 default)")
        clip = WALKER_VELOCITY_CLIP if isinstance(base, Walker2dEnv) else None
        return PlanarLayout(nq=model.nq, nv=model.nv, velocity_clip=clip)
    raise ValueError(
        f"set_state/simulate support Reacher, HalfCheetah and Walker2d v5 envs, got {type(base).__name__}"
    )


def _as_batch(value, name: str, width: int, env_name: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name} must have shape (B, {width}) for {env_name}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} holds non-finite values (NaN or inf)")
    return array


def _name(base_env) -> str:
    return base_env.spec.id if base_env.spec is not None else type(base_env).__name__


def _to_numpy(value):
    """numpy view of a numpy array, list or torch tensor (detached, on the CPU)."""
    if hasattr(value, "detach"):
        return value.detach().cpu().numpy()
    return value


def set_state(env, obs) -> np.ndarray:
    """Put `env`'s simulator in the state that `obs` describes; return the env's obs of it.

    Zeroes the solver warm start, so the next `env.step` does not depend on earlier steps.
    """
    layout = layout_of(env)
    base = env.unwrapped
    obs = np.asarray(_to_numpy(obs), dtype=np.float64)
    if obs.shape != (layout.obs_dim,):
        raise ValueError(f"obs must have shape ({layout.obs_dim},) for {_name(base)}, got {obs.shape}")
    batch = _as_batch(obs[None], "obs", layout.obs_dim, _name(base))
    qpos, qvel = layout.to_qpos_qvel(batch)
    base.data.qacc_warmstart[:] = 0.0
    base.set_state(qpos[0], qvel[0])
    return base._get_obs()


class BatchSimulator:
    """Steps B copies of one env's model from B observations, in parallel (mujoco.rollout).

    Holds one MjData per thread and a persistent thread pool; build it once and call it
    many times (`simulate` keeps one per env for you).
    """

    def __init__(self, env, nthread: int | None = None):
        base = env.unwrapped
        self.layout = layout_of(env)
        self.model = base.model
        self.frame_skip = base.frame_skip
        self.name = _name(base)
        self.nthread = nthread or len(os.sched_getaffinity(0))
        self._datas = [mujoco.MjData(self.model) for _ in range(self.nthread)]
        self._pool = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._state_size = mujoco.mj_stateSize(self.model, _FULLPHYSICS)

    def __call__(self, states, actions):
        """next_states[B, d] after one env step from states[B, d] under actions[B, a]."""
        as_torch = hasattr(states, "detach")
        like = states
        states = _as_batch(_to_numpy(states), "states", self.layout.obs_dim, self.name)
        actions = _as_batch(_to_numpy(actions), "actions", self.model.nu, self.name)
        if len(actions) != len(states):
            raise ValueError(f"actions must have shape ({len(states)}, {self.model.nu}) "
                             f"to match states, got {actions.shape}")
        qpos, qvel = self.layout.to_qpos_qvel(states)
        nq, nv = self.model.nq, self.model.nv
        initial = np.zeros((len(states), self._state_size))
        initial[:, 1 : 1 + nq] = qpos  # FULLPHYSICS = [time, qpos, qvel, act, ...]
        initial[:, 1 + nq : 1 + nq + nv] = qvel
        trajectory, _ = self._pool.rollout(
            self.model,
            self._datas,
            initial,
            actions[:, None, :],  # the same control for every physics substep
            nstep=self.frame_skip,
            initial_warmstart=np.zeros((len(states), nv)),
        )
        final = trajectory[:, -1]
        next_states = self.layout.to_obs(final[:, 1 : 1 + nq], final[:, 1 + nq : 1 + nq + nv])
        if as_torch:
            import torch

            return torch.as_tensor(next_states, dtype=like.dtype, device=like.device)
        return next_states

    def close(self) -> None:
        self._pool.close()


_SIMULATORS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_SIMULATORS_BY_ID: dict[str, BatchSimulator] = {}


def simulator(env_or_id) -> BatchSimulator:
    """The cached BatchSimulator of an env (wrapped or not) or of a registered env id."""
    if isinstance(env_or_id, str):
        if env_or_id not in _SIMULATORS_BY_ID:
            import gymnasium as gym

            import cdpc.envs.mujoco_pairs  # noqa: F401  registers the cdpc/ ids

            _SIMULATORS_BY_ID[env_or_id] = BatchSimulator(gym.make(env_or_id))
        return _SIMULATORS_BY_ID[env_or_id]
    base = env_or_id.unwrapped
    if base not in _SIMULATORS:
        _SIMULATORS[base] = BatchSimulator(env_or_id)
    return _SIMULATORS[base]


def simulate(env_or_id, states, actions):
    """Batched env step from observations: next_states[B, d_src] (numpy, or torch if states is).

    `env_or_id` is a Reacher, HalfCheetah or Walker2d v5 env (wrapped or not, stock or
    edited) or its registered id. Equals `set_state(env, s)` then `env.step(a)` for each
    row (to round-off), without touching the env.
    """
    return simulator(env_or_id)(states, actions)
