"""Domain pairs: a source env, a target env, and the source reward as a torch function.

`pair(name)` is the one entry point later stages use. Each family module
(`mujoco_pairs`, `robosuite_pairs`) contributes its pairs through a `pairs()` function.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gymnasium as gym


# The study's domain pairs, in one table: pair -> (family, source env id, target env id). It
# lives here, apart from the simulators, so that params can be validated without importing
# them (robosuite's first import is slow); each family module builds the pairs of its family
# from it (a test checks that they agree).
PAIR_TABLE: dict[str, tuple[str, str, str]] = {
    **{f"reacher-{n}joints": ("mujoco", "cdpc/Reacher-obsreward-v0", f"cdpc/Reacher-{n}joints-v0") for n in (3, 4, 5, 6)},
    "halfcheetah-3legs": ("mujoco", "cdpc/HalfCheetah-obsreward-v0", "cdpc/HalfCheetah-3legs-v0"),
    "walker-head": ("mujoco", "cdpc/Walker2d-obsreward-v0", "cdpc/Walker2d-head-v0"),
    "halfcheetah-stand": ("mujoco", "cdpc/HalfCheetah-obsreward-v0", "cdpc/HalfCheetah-stand-v0"),
    "panda-iiwa-lift": ("robosuite", "cdpc/Panda-Lift-v0", "cdpc/IIWA-Lift-v0"),
    "panda-iiwa-door": ("robosuite", "cdpc/Panda-Door-v0", "cdpc/IIWA-Door-v0"),
    "panda-iiwa-nutassemblyround": ("robosuite", "cdpc/Panda-NutAssemblyRound-v0", "cdpc/IIWA-NutAssemblyRound-v0"),
    "panda-stack-pickplace": ("robosuite", "cdpc/Panda-Stack-v0", "cdpc/Panda-PickPlaceCan-v0"),
}
PAIR_ENV_IDS: dict[str, tuple[str, str]] = {name: (source, target) for name, (_, source, target) in PAIR_TABLE.items()}
MUJOCO_PAIR_NAMES = tuple(name for name, (family, _, _) in PAIR_TABLE.items() if family == "mujoco")
ROBOSUITE_PAIR_NAMES = tuple(name for name, (family, _, _) in PAIR_TABLE.items() if family == "robosuite")
PAIR_NAMES = tuple(PAIR_TABLE)


def env_key(env_id: str) -> str:
    """The short name of an env id, used in params and stage names: 'cdpc/X-v0' -> 'X-v0'."""
    return env_id.split("/")[-1]


def task_envs(tasks) -> dict[str, dict[str, str]]:
    """`tasks` as params.yaml's study.tasks writes them: {task: {source: ENV, target: ENV}}.

    DVC reads the mapping to give each task's stages its own two envs' files as deps (it cannot
    look names up in this module); config checks that params.yaml's copy agrees with this one.
    """
    return {task: dict(zip(("source", "target"), map(env_key, PAIR_ENV_IDS[task]))) for task in tasks}


# Every env of every pair by its key, e.g. {"Reacher-3joints-v0": "cdpc/Reacher-3joints-v0"}.
ENV_IDS: dict[str, str] = {env_key(i): i for ids in PAIR_ENV_IDS.values() for i in ids}
_ROBOSUITE_ENV_IDS = frozenset(i for name in ROBOSUITE_PAIR_NAMES for i in PAIR_ENV_IDS[name])


def make_env(env: str, **kwargs) -> gym.Env:
    """gym.make an env of the study by id or key, registering its family first."""
    env_id = ENV_IDS.get(env, env)
    if env_id not in ENV_IDS.values():
        raise KeyError(f"unknown env {env!r}; known envs: {', '.join(ENV_IDS)}")
    if env_id in _ROBOSUITE_ENV_IDS:
        from cdpc.envs import robosuite_pairs as family
    else:
        from cdpc.envs import mujoco_pairs as family
    family.register_envs()
    return gym.make(env_id, **kwargs)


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
