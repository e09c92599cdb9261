"""Source rewards as batched, differentiable torch functions of source observations.

Why: the preference loss (Eq. 2) and the cross-domain MPC score *decoded* source states, so
the reward must be a function of (states, actions, next_states) that gradients flow through.
Each function takes tensors shaped (..., d) with the same leading dims and returns (...).
It equals the source env's reward for that transition (tests check <= 1e-5 over random and
controller rollouts), computed in the inputs' dtype; use float64 to compare with the env.

What each reward reads (obs indices are those of the source observation):
- cdpc/Reacher-obsreward-v0 (and stock Reacher-v5): -|fingertip - target| - |a|^2 with
  fingertip - target = next_obs[8:10]. The env takes the 3-d norm; the z difference is
  always 0 (arm and target both at z = 0.01), so the 2-d vector in the observation gives
  the same number.
- cdpc/HalfCheetah-obsreward-v0: next_obs[8] - 0.1 |a|^2 (next_obs[8] = x velocity).
- cdpc/Walker2d-obsreward-v0: next_obs[8] + healthy - 0.001 |a|^2, with next_obs[8] the x
  velocity clipped to +-10 (as in the observation) and healthy = 1 when 0.8 < z < 2 and
  -1 < pitch < 1 (z = next_obs[0], pitch = next_obs[1]), else 0. The healthy term is a step
  function: its gradient is 0, as it must be for a constant bonus.

Stock Reacher-v5 reads fingertip - target from body positions that lag the state (see
cdpc.envs.mujoco_envs.ReacherNJointsEnv); this function equals its reward too, because it
reads the same lagged numbers from the observation.

The term that cannot be computed from observations: stock HalfCheetah-v5 and Walker2d-v5
reward the x displacement over the env step divided by dt, and the observation excludes x.
The sources of this study therefore use the x velocity at the next state (the two
"obsreward" ids above; see cdpc.envs.mujoco_envs). On stock envs these functions differ from
the stock reward by that term only.
"""

from __future__ import annotations

from typing import Callable

import torch

from cdpc.envs.mujoco_envs import WALKER_VELOCITY_CLIP

WALKER_HEALTHY_Z = (0.8, 2.0)  # Walker2d-v5's healthy_z_range and healthy_angle_range
WALKER_HEALTHY_PITCH = (-1.0, 1.0)


def check_transition(
    states: torch.Tensor, actions: torch.Tensor, next_states: torch.Tensor, obs_dim: int, act_dim: int,
    env_id: str,
) -> None:
    """Raise ValueError naming the argument when a shape does not fit the source env."""
    for arg, value, dim in (("states", states, obs_dim), ("actions", actions, act_dim),
                            ("next_states", next_states, obs_dim)):
        if not isinstance(value, torch.Tensor):
            raise ValueError(f"{arg} must be a torch.Tensor, got {type(value).__name__}")
        if value.ndim == 0 or value.shape[-1] != dim:
            raise ValueError(f"{arg} must have shape (..., {dim}) for {env_id}, got {tuple(value.shape)}")
    batch = states.shape[:-1]
    for arg, value in (("actions", actions), ("next_states", next_states)):
        if value.shape[:-1] != batch:
            raise ValueError(
                f"{arg} must have the leading shape {tuple(batch)} of states, got {tuple(value.shape)}"
            )


def reacher_reward(
    states: torch.Tensor, actions: torch.Tensor, next_states: torch.Tensor
) -> torch.Tensor:
    """Reacher: -|fingertip - target| - |a|^2, distance read from next_states[..., 8:10]."""
    check_transition(states, actions, next_states, 10, 2, "Reacher")
    distance = torch.linalg.vector_norm(next_states[..., 8:10], dim=-1)
    return -distance - actions.square().sum(-1)


def halfcheetah_reward(
    states: torch.Tensor, actions: torch.Tensor, next_states: torch.Tensor
) -> torch.Tensor:
    """cdpc/HalfCheetah-obsreward-v0: x velocity after the step - 0.1 |a|^2."""
    check_transition(states, actions, next_states, 17, 6, "cdpc/HalfCheetah-obsreward-v0")
    return next_states[..., 8] - 0.1 * actions.square().sum(-1)


def walker2d_reward(
    states: torch.Tensor, actions: torch.Tensor, next_states: torch.Tensor
) -> torch.Tensor:
    """cdpc/Walker2d-obsreward-v0: clipped x velocity + healthy bonus - 0.001 |a|^2."""
    check_transition(states, actions, next_states, 17, 6, "cdpc/Walker2d-obsreward-v0")
    z, pitch = next_states[..., 0], next_states[..., 1]
    healthy = (
        (z > WALKER_HEALTHY_Z[0]) & (z < WALKER_HEALTHY_Z[1])
        & (pitch > WALKER_HEALTHY_PITCH[0]) & (pitch < WALKER_HEALTHY_PITCH[1])
    ).to(next_states.dtype)
    velocity = next_states[..., 8].clamp(-WALKER_VELOCITY_CLIP, WALKER_VELOCITY_CLIP)
    return velocity + healthy - 0.001 * actions.square().sum(-1)


REWARDS: dict[str, Callable[..., torch.Tensor]] = {
    "cdpc/Reacher-obsreward-v0": reacher_reward,
    "Reacher-v5": reacher_reward,
    "cdpc/HalfCheetah-obsreward-v0": halfcheetah_reward,
    "cdpc/Walker2d-obsreward-v0": walker2d_reward,
}


def reward_function(source_id: str) -> Callable[..., torch.Tensor]:
    """The torch reward of a source env id; KeyError listing the known ids otherwise."""
    if source_id not in REWARDS:
        raise KeyError(f"no source reward for {source_id!r}; known source ids: {', '.join(REWARDS)}")
    return REWARDS[source_id]
