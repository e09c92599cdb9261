"""Build an env or a domain pair of the study by name, through the family module that owns it.

The pair table (`cdpc.envs.pairs`) says each pair's family; a family module registers its
gymnasium ids and builds its `DomainPair`s (`register_envs()`, `pairs()`). It is imported
only when one of its envs is first asked for, because robosuite's first import is slow.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from cdpc.envs.pairs import ENV_FAMILIES, ENV_IDS, PAIR_NAMES, PAIR_TABLE, DomainPair

FAMILY_MODULES = {"mujoco": "cdpc.envs.mujoco_pairs", "robosuite": "cdpc.envs.robosuite_pairs"}


def _family(name: str):
    return importlib.import_module(FAMILY_MODULES[name])


def make_env(env: str, **kwargs) -> gym.Env:
    """gym.make an env of the study by id or key, registering its family first."""
    env_id = ENV_IDS.get(env, env)
    if env_id not in ENV_FAMILIES:
        raise KeyError(f"unknown env {env!r}; known envs: {', '.join(ENV_IDS)}")
    _family(ENV_FAMILIES[env_id]).register_envs()
    return gym.make(env_id, **kwargs)


def pair_names() -> tuple[str, ...]:
    return PAIR_NAMES


def pair(name: str) -> DomainPair:
    """The DomainPair of a pair name of the table."""
    if name not in PAIR_TABLE:
        raise KeyError(f"unknown domain pair {name!r}; known pairs: {', '.join(PAIR_NAMES)}")
    family, _, _ = PAIR_TABLE[name]
    return _family(family).pairs()[name]
