"""The study's domain pairs as data: the pair table, and what a pair is (`DomainPair`).

A leaf module: it imports no simulator, so params can be checked quickly. The family
modules (`mujoco_pairs`, `robosuite_pairs`) build each family's envs and pairs from this
table, and `cdpc.envs.families` finds the right one for a name (`make_env`, `pair`).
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
# Every env id -> its family ("mujoco", "robosuite"): the family module that registers it.
ENV_FAMILIES: dict[str, str] = {i: family for family, source, target in PAIR_TABLE.values() for i in (source, target)}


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
