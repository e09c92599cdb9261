"""The MuJoCo domain pairs and the gymnasium ids of their environments.

Importing this module registers every id below with gymnasium (once; importing it again,
or calling `register_envs()` again, changes nothing). `pairs()` returns the DomainPair of
each MuJoCo pair name in `cdpc.envs.pairs.MUJOCO_PAIR_NAMES`.

Target ids (namespace "cdpc/"; version 0 is this project's first version of each):
    cdpc/Reacher-3joints-v0 .. cdpc/Reacher-6joints-v0, cdpc/HalfCheetah-3legs-v0,
    cdpc/Walker2d-head-v0, cdpc/HalfCheetah-stand-v0
Source ids: cdpc/Reacher-obsreward-v0, cdpc/HalfCheetah-obsreward-v0,
cdpc/Walker2d-obsreward-v0: the stock v5 models, dynamics and observation layouts, with the
reward an exact function of the next observation (see `cdpc.envs.mujoco_envs` for the one
change each makes and why).
"""

from __future__ import annotations

from functools import partial

import gymnasium as gym

from cdpc.envs import source_rewards
from cdpc.envs.mujoco_envs import reacher_obs_dim
from cdpc.envs.pairs import MUJOCO_PAIR_NAMES, PAIR_ENV_IDS, DomainPair

_ENVS = "cdpc.envs.mujoco_envs"

# id -> (entry point class, constructor kwargs, max_episode_steps, observation dim, action dim)
ENV_SPECS: dict[str, tuple[str, dict, int, int, int]] = {
    **{
        f"cdpc/Reacher-{n}joints-v0": ("ReacherNJointsEnv", {"n_joints": n}, 50, reacher_obs_dim(n), n)
        for n in (3, 4, 5, 6)
    },
    "cdpc/HalfCheetah-3legs-v0": ("HalfCheetah3LegsEnv", {}, 1000, 23, 9),
    "cdpc/Walker2d-head-v0": ("Walker2dHeadEnv", {}, 1000, 19, 7),
    "cdpc/HalfCheetah-stand-v0": ("HalfCheetahStandEnv", {}, 1000, 17, 6),
    "cdpc/Reacher-obsreward-v0": ("ReacherNJointsEnv", {"n_joints": 2, "xml_file": "reacher.xml"}, 50, 10, 2),
    "cdpc/HalfCheetah-obsreward-v0": ("HalfCheetahObsRewardEnv", {}, 1000, 17, 6),
    "cdpc/Walker2d-obsreward-v0": ("Walker2dObsRewardEnv", {}, 1000, 17, 6),
}
STOCK_DIMS = {"Reacher-v5": (10, 2)}

# pair name -> (source id, target id): the MuJoCo rows of the study's one pair table
PAIR_IDS = {name: PAIR_ENV_IDS[name] for name in MUJOCO_PAIR_NAMES}


def register_envs() -> None:
    """Register every id of ENV_SPECS with gymnasium, skipping those already registered."""
    for env_id, (class_name, kwargs, max_steps, _, _) in ENV_SPECS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=f"{_ENVS}:{class_name}",
                kwargs=kwargs,
                max_episode_steps=max_steps,
            )


def env_dims(env_id: str) -> tuple[int, int]:
    """(observation dim, action dim) of a source or target id, without building the env."""
    if env_id in STOCK_DIMS:
        return STOCK_DIMS[env_id]
    _, _, _, obs_dim, act_dim = ENV_SPECS[env_id]
    return obs_dim, act_dim


def pairs() -> dict[str, DomainPair]:
    """Every MuJoCo DomainPair by name. Building it makes no env (the factories do)."""
    register_envs()
    result = {}
    for name, (source_id, target_id) in PAIR_IDS.items():
        source_obs, source_act = env_dims(source_id)
        target_obs, target_act = env_dims(target_id)
        result[name] = DomainPair(
            name=name,
            source_id=source_id,
            target_id=target_id,
            make_source=partial(gym.make, source_id),
            make_target=partial(gym.make, target_id),
            source_reward=source_rewards.reward_function(source_id),
            source_obs_dim=source_obs,
            source_act_dim=source_act,
            target_obs_dim=target_obs,
            target_act_dim=target_act,
        )
    return result


register_envs()
