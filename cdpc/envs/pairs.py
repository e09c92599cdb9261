"""Domain pairs: a source env, a target env, and the source reward as a torch function.

`pair(name)` is the one entry point later stages use. Each family module
(`mujoco_pairs`, `robosuite_pairs`) contributes its pairs through a `pairs()` function.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gymnasium as gym


# The pair names, fixed here so that params can be validated without importing
# the simulators (robosuite's first import is slow). A test checks they match.
MUJOCO_PAIR_NAMES = (
    "reacher-3joints",
    "reacher-4joints",
    "reacher-5joints",
    "reacher-6joints",
    "halfcheetah-3legs",
    "walker-head",
    "halfcheetah-stand",
)
ROBOSUITE_PAIR_NAMES = (
    "panda-iiwa-lift",
    "panda-iiwa-door",
    "panda-iiwa-nutassemblyround",
    "panda-stack-pickplace",
)
PAIR_NAMES = MUJOCO_PAIR_NAMES + ROBOSUITE_PAIR_NAMES


@dataclass(frozen=True)
class DomainPair:
    """Everything a cross-domain method needs to know about one source/target pair.

    source_reward(states, actions, next_states) -> rewards: batched, differentiable torch
    function of source quantities shaped (..., d); equals the source env's own reward.
    """

    name: str
    source_id: str
    target_id: str
    make_source: Callable[..., gym.Env]
    make_target: Callable[..., gym.Env]
    source_reward: Callable
    source_obs_dim: int
    source_act_dim: int
    target_obs_dim: int
    target_act_dim: int


def pair_names() -> tuple[str, ...]:
    return PAIR_NAMES


def pair(name: str) -> DomainPair:
    if name not in PAIR_NAMES:
        raise KeyError(f"unknown domain pair {name!r}; known pairs: {', '.join(PAIR_NAMES)}")
    if name in MUJOCO_PAIR_NAMES:
        from cdpc.envs import mujoco_pairs as family
    else:
        from cdpc.envs import robosuite_pairs as family
    return family.pairs()[name]
