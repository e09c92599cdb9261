"""robosuite domain pairs: construction, gym API, seeding, horizon, rendering, source rewards.

Every env is built once for the module (robosuite builds are ~1 s each, the first one of a
process longer for numba's JIT), and rollouts are short except the reward check, which
spreads its 1000 steps over the four sources (250 each: 150 scripted steps that reach,
grasp and lift, or stack on Stack, then random actions); two more short rollouts start from
written success states (door open, nut on its peg).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from cdpc.envs import pair
from cdpc.envs.pairs import ROBOSUITE_PAIR_NAMES
from cdpc.envs import robosuite_envs, robosuite_pairs, robosuite_rewards

SOURCE_TARGET_KEY = {  # the position the reach-grasp-lift script goes for, per source task
    "Lift": "cube_pos",
    "Door": "handle_pos",
    "NutAssemblyRound": "round_nut_handle_pos",
    "Stack": "cubeA_pos",
}

# What the scripted phase must reach: success on Lift and Stack; past reaching elsewhere.
MIN_SCRIPTED_REWARD = {"Lift": 0.99, "Door": 0.25, "NutAssemblyRound": 0.4, "Stack": 0.99}


@pytest.fixture(scope="module")
def pairs():
    return {name: pair(name) for name in ROBOSUITE_PAIR_NAMES}


@pytest.fixture(scope="module")
def envs(pairs):
    """(pair name, "source" | "target") -> env, each built once."""
    built = {}
    for name, p in pairs.items():
        built[name, "source"] = p.make_source()
        built[name, "target"] = p.make_target()
    yield built
    for env in built.values():
        env.close()


def test_pair_names_match_registry():
    assert tuple(robosuite_pairs.pairs()) == ROBOSUITE_PAIR_NAMES


def test_unknown_names_list_the_known_ones():
    with pytest.raises(KeyError, match="panda-iiwa-lift"):
        pair("panda-kuka-lift")
    with pytest.raises(KeyError, match="NutAssemblyRound"):
        robosuite_envs.obs_layout("Wipe", "Panda")
    with pytest.raises(KeyError, match="IIWA"):
        robosuite_envs.obs_layout("Lift", "Sawyer")
    with pytest.raises(ValueError, match="JOINT_VELOCITY"):
        robosuite_envs.act_dim("Lift", "Panda", controller="OSC_POSITION")


def test_registration_is_idempotent():
    robosuite_pairs.register_envs()
    robosuite_pairs.register_envs()
    for gid in robosuite_pairs.env_ids():
        assert gid in gym.registry


@pytest.mark.parametrize("name", ROBOSUITE_PAIR_NAMES)
def test_dims_match_spaces(pairs, envs, name):
    p = pairs[name]
    src, tgt = envs[name, "source"], envs[name, "target"]
    assert src.observation_space.shape == (p.source_obs_dim,)
    assert src.action_space.shape == (p.source_act_dim,)
    assert tgt.observation_space.shape == (p.target_obs_dim,)
    assert tgt.action_space.shape == (p.target_act_dim,)
    assert src.spec.id == p.source_id and tgt.spec.id == p.target_id
    obs, _ = tgt.reset(seed=0)
    assert obs.shape == (p.target_obs_dim,) and obs.dtype == np.float64


@pytest.mark.parametrize("side", ["source", "target"])
@pytest.mark.filterwarnings("ignore:.*A Box observation space m:UserWarning")  # unbounded obs, as MuJoCo's
@pytest.mark.parametrize("name", ROBOSUITE_PAIR_NAMES)
def test_check_env(envs, name, side):
    check_env(envs[name, side].unwrapped, skip_render_check=True)


@pytest.mark.parametrize("name", ROBOSUITE_PAIR_NAMES)
def test_same_seed_same_observations(envs, name):
    env = envs[name, "target"]

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        seq = [obs]
        for _ in range(5):
            seq.append(env.step(env.action_space.sample())[0])
        return np.array(seq)

    first, again, other = rollout(11), rollout(11), rollout(12)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first[0], other[0]), "a different seed should place the objects elsewhere"


def test_same_seed_same_observations_whatever_ran_before():
    """robosuite draws Lift's cube size from numpy's global stream when it builds the model."""
    observations = []
    for global_seed in (1, 2):
        np.random.seed(global_seed)  # what earlier code in the process left behind
        env = robosuite_envs.RobosuiteEnv("Lift", "Panda")
        observations.append(env.reset(seed=0)[0])
        env.close()
    np.testing.assert_array_equal(*observations)
    state = np.random.get_state()
    robosuite_envs.RobosuiteEnv("Lift", "Panda").close()
    assert np.array_equal(np.random.get_state()[1], state[1]), "building an env must give the global stream back"


def test_horizon_is_truncation_not_termination():
    env = robosuite_pairs.make("cdpc/Panda-Door-v0", horizon=3)
    try:
        env.reset(seed=0)
        flags = [env.step(np.zeros(7, dtype=np.float32))[2:4] for _ in range(3)]
        assert flags == [(False, False), (False, False), (False, True)]
        env.reset()  # a fresh episode after the horizon
        assert env.step(np.zeros(7, dtype=np.float32))[2:4] == (False, False)
    finally:
        env.close()


def test_joint_velocity_controller():
    env = robosuite_pairs.make("cdpc/IIWA-Lift-v0", controller="JOINT_VELOCITY")
    try:
        assert env.action_space.shape == (robosuite_envs.act_dim("Lift", "IIWA", "JOINT_VELOCITY"),) == (8,)
        env.reset(seed=0)
        obs, *_ = env.step(env.action_space.sample())
        assert obs.shape == env.observation_space.shape
    finally:
        env.close()


def test_wrong_action_shape_raises(envs):
    env = envs["panda-iiwa-lift", "source"]
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.unwrapped.step(np.zeros(3))


def test_headless_render_frame():
    env = robosuite_pairs.make("cdpc/Panda-Lift-v0", render_mode="rgb_array", render_size=(64, 96))
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
        assert frame.std() > 1.0, "the frame should show a scene, not a blank image"
    finally:
        env.close()


def test_reward_constants_match_models(envs):
    lift = envs["panda-iiwa-lift", "source"].unwrapped.raw
    stack = envs["panda-stack-pickplace", "source"].unwrapped.raw
    nut = envs["panda-iiwa-nutassemblyround", "source"].unwrapped.raw
    door = envs["panda-iiwa-door", "source"].unwrapped.raw
    assert lift.model.mujoco_arena.table_offset[2] == robosuite_rewards.LIFT_TABLE_Z
    assert stack.table_offset[2] == robosuite_rewards.STACK_TABLE_Z
    assert nut.table_offset[2] == robosuite_rewards.NUT_TABLE_OFFSET_Z
    np.testing.assert_allclose(nut.sim.data.body_xpos[nut.table_body_id][2], robosuite_rewards.NUT_TABLE_BODY_Z)
    np.testing.assert_allclose(nut.sim.data.body_xpos[nut.peg2_body_id][:2], robosuite_rewards.NUT_ROUND_PEG_XY)
    assert nut.nuts[nut.nut_id].name == "RoundNut" and nut.nut_id == 1
    assert door.use_latch


def _toward(goal, eef, grip):
    """An OSC_POSE action moving the gripper site toward `goal` (grip +1 closes, -1 opens)."""
    action = np.zeros(7)
    action[:3] = np.clip(10.0 * (goal - eef), -1.0, 1.0)
    action[6] = grip
    return action


def _reach_grasp_lift(obs, t, layout, task):
    """Reach for the task's object, close the gripper there, then lift (Door: press the handle)."""
    to_target = obs[layout[SOURCE_TARGET_KEY[task]]] - obs[layout["robot0_eef_pos"]]
    action = np.zeros(7)
    action[:3] = 10.0 * to_target
    if task != "Door" and np.linalg.norm(to_target[:2]) > 0.02:
        action[2] += 0.5  # approach from above
    action[6] = 1.0 if np.linalg.norm(to_target) < 0.02 else -1.0
    if t > 100:  # lift what is held; on the door, press the handle down to unlatch it
        action[2], action[6] = (-1.0, 1.0) if task == "Door" else (1.0, 1.0)
    return action


class _StackCubes:
    """A waypoint script that picks cube A and sets it down on cube B (stacked in ~110 steps)."""

    def __init__(self):
        self.phase, self.steps_in_phase = 0, 0

    def __call__(self, obs, t, layout, task):
        a, b, eef = obs[layout["cubeA_pos"]], obs[layout["cubeB_pos"]], obs[layout["robot0_eef_pos"]]
        waypoints = [  # (goal, grip, leave when: "near" or a step count)
            (a + [0, 0, 0.08], -1.0, "near"),
            (a, -1.0, "near"),
            (a, 1.0, 10),
            (np.r_[a[:2], b[2] + 0.12], 1.0, "near"),
            (b + [0, 0, 0.12], 1.0, "near"),
            (b + [0, 0, 0.055], 1.0, "near"),
            (b + [0, 0, 0.1], -1.0, None),
        ]
        goal, grip, leave = waypoints[self.phase]
        self.steps_in_phase += 1
        if (leave == "near" and np.linalg.norm(goal - eef) < 0.01) or self.steps_in_phase == leave:
            self.phase, self.steps_in_phase = self.phase + 1, 0
        return _toward(goal, eef, grip)


def _scripted_then_random(env, steps, seed, scripted_steps=150):
    """A scripted phase (non-trivial rewards: grasping, lifting, stacking), then random actions."""
    unwrapped = env.unwrapped
    script = _StackCubes() if unwrapped.task == "Stack" else _reach_grasp_lift
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    next_obs, rewards = [], []
    for t in range(steps):
        if t < scripted_steps:
            action = np.clip(script(obs, t, unwrapped.layout, unwrapped.task) + rng.normal(0.0, 0.05, 7), -1.0, 1.0)
        else:
            action = rng.uniform(-1.0, 1.0, 7)
        obs, reward, terminated, truncated, _ = env.step(action.astype(np.float32))
        next_obs.append(obs)
        rewards.append(reward)
    return np.array(next_obs), np.array(rewards)


@pytest.mark.parametrize("name", ROBOSUITE_PAIR_NAMES)
def test_source_reward_equals_env_reward(pairs, envs, name):
    env = envs[name, "source"]
    next_obs, rewards = _scripted_then_random(env, steps=250, seed=5)
    states = torch.tensor(next_obs, requires_grad=True)
    predicted = pairs[name].source_reward(None, None, states)
    assert predicted.shape == (250,)
    np.testing.assert_allclose(predicted.detach().numpy(), rewards, atol=1e-5, rtol=0)
    assert rewards.max() > MIN_SCRIPTED_REWARD[env.unwrapped.task], "the scripted phase should beat mere reaching"
    # batched over (B, T, d) and differentiable
    batched = pairs[name].source_reward(None, None, states.reshape(5, 50, -1))
    assert batched.shape == (5, 50)
    batched.sum().backward()
    assert torch.isfinite(states.grad).all() and states.grad.abs().sum() > 0


def test_source_reward_rejects_wrong_width(pairs):
    with pytest.raises(ValueError, match="last dimension"):
        pairs["panda-iiwa-lift"].source_reward(None, None, torch.zeros(4, 3))


@pytest.mark.parametrize("name", ["panda-iiwa-door", "panda-iiwa-nutassemblyround"])
def test_source_reward_success_branch(pairs, envs, name):
    """The success branches the scripts do not reach: door opened, round nut dropped on its peg."""
    env = envs[name, "source"]
    unwrapped = env.unwrapped
    env.reset(seed=3)
    raw, sim = unwrapped.raw, unwrapped.raw.sim
    if unwrapped.task == "Door":
        sim.data.qpos[raw.hinge_qpos_addr] = 0.5
    else:
        peg_x, peg_y = robosuite_rewards.NUT_ROUND_PEG_XY
        sim.data.set_joint_qpos(raw.nuts[raw.nut_id].joints[0], np.array([peg_x, peg_y, 0.84, 1.0, 0.0, 0.0, 0.0]))
    sim.forward()
    next_obs, rewards = [], []
    for _ in range(10):
        obs, reward, *_ = env.step(np.zeros(7, dtype=np.float32))
        next_obs.append(obs)
        rewards.append(reward)
    predicted = pairs[name].source_reward(None, None, torch.tensor(np.array(next_obs)))
    np.testing.assert_allclose(predicted.numpy(), rewards, atol=1e-5, rtol=0)
    assert max(rewards) == 1.0, "the state written should count as a success"
