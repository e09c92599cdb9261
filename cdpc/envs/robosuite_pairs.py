"""The robosuite domain pairs and their gymnasium ids.

Cross-robot pairs (same task, Panda -> IIWA): Lift, Door, NutAssemblyRound.
Cross-task pair (same robot, Panda): Stack -> PickPlaceCan (PickPlace with the can as its
single object; the can, like Stack's cube, is grasped from the table and carried).

Ids live in the "cdpc" namespace, e.g. "cdpc/Panda-Lift-v0". Registration is idempotent:
`register_envs()` may be called any number of times. gym.make accepts the env's keyword
arguments: controller ("OSC_POSE" | "JOINT_VELOCITY"), horizon, render_mode, camera,
render_size.
"""

from __future__ import annotations

from functools import partial

import gymnasium as gym

from cdpc.envs.pairs import ROBOSUITE_PAIR_NAMES, DomainPair
from cdpc.envs.robosuite_envs import act_dim, obs_dim
from cdpc.envs.robosuite_rewards import SOURCE_REWARDS

#: pair name -> ((source task, source robot), (target task, target robot))
PAIR_DOMAINS = {
    "panda-iiwa-lift": (("Lift", "Panda"), ("Lift", "IIWA")),
    "panda-iiwa-door": (("Door", "Panda"), ("Door", "IIWA")),
    "panda-iiwa-nutassemblyround": (("NutAssemblyRound", "Panda"), ("NutAssemblyRound", "IIWA")),
    "panda-stack-pickplace": (("Stack", "Panda"), ("PickPlaceCan", "Panda")),
}
assert tuple(PAIR_DOMAINS) == ROBOSUITE_PAIR_NAMES, "keep PAIR_DOMAINS in step with pairs.ROBOSUITE_PAIR_NAMES"

ENTRY_POINT = "cdpc.envs.robosuite_envs:RobosuiteEnv"


def env_id(task: str, robot: str) -> str:
    return f"cdpc/{robot}-{task}-v0"


def env_ids() -> tuple[str, ...]:
    """Every robosuite id this module registers (sources first, then targets)."""
    domains = [d for src, tgt in PAIR_DOMAINS.values() for d in (src, tgt)]
    return tuple(dict.fromkeys(env_id(task, robot) for task, robot in domains))


def register_envs() -> None:
    for src, tgt in PAIR_DOMAINS.values():
        for task, robot in (src, tgt):
            gid = env_id(task, robot)
            if gid not in gym.registry:
                gym.register(id=gid, entry_point=ENTRY_POINT, kwargs={"task": task, "robot": robot})


def make(gym_id: str, **kwargs) -> gym.Env:
    register_envs()
    return gym.make(gym_id, **kwargs)


def pairs(controller: str = "OSC_POSE") -> dict[str, DomainPair]:
    """name -> DomainPair. Dimensions are for `controller` (the default of make_*)."""
    register_envs()
    result = {}
    for name, ((s_task, s_robot), (t_task, t_robot)) in PAIR_DOMAINS.items():
        s_id, t_id = env_id(s_task, s_robot), env_id(t_task, t_robot)
        result[name] = DomainPair(
            name=name,
            source_id=s_id,
            target_id=t_id,
            make_source=partial(make, s_id, controller=controller),
            make_target=partial(make, t_id, controller=controller),
            source_reward=SOURCE_REWARDS[s_task],
            source_obs_dim=obs_dim(s_task, s_robot),
            source_act_dim=act_dim(s_task, s_robot, controller),
            target_obs_dim=obs_dim(t_task, t_robot),
            target_act_dim=act_dim(t_task, t_robot, controller),
        )
    return result
