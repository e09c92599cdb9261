"""MuJoCo domain pairs: registration, spaces, checker, seeding, rendering, source rewards,
set_state and batched simulation (cdpc.envs.mujoco_pairs and the modules it uses)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from cdpc.envs import morphology, mujoco_pairs, pair
from cdpc.envs.pairs import MUJOCO_PAIR_NAMES
from cdpc.envs.simulate import BatchSimulator, set_state, simulate
from cdpc.envs.source_rewards import reward_function

PAIRS = mujoco_pairs.pairs()
TARGET_IDS = sorted({p.target_id for p in PAIRS.values()})
SOURCE_IDS = sorted({p.source_id for p in PAIRS.values()})
ALL_IDS = SOURCE_IDS + TARGET_IDS


def make(env_id: str) -> gym.Env:
    return gym.make(env_id)


def sinusoid_controller(t: int, act_dim: int) -> np.ndarray:
    """A deterministic, non-random 'policy': phase-shifted sines, amplitude 0.9."""
    return (0.9 * np.sin(0.25 * t + np.arange(act_dim))).astype(np.float32)


def rollout(env: gym.Env, steps: int, seed: int, policy: str):
    """(states, actions, next_states, rewards) of `steps` transitions; resets at episode ends."""
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    act_dim = env.action_space.shape[0]
    states, actions, next_states, rewards = [], [], [], []
    for t in range(steps):
        action = env.action_space.sample() if policy == "random" else sinusoid_controller(t, act_dim)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        states.append(obs)
        actions.append(action)
        next_states.append(next_obs)
        rewards.append(reward)
        obs = env.reset()[0] if terminated or truncated else next_obs
    return tuple(np.array(x, dtype=np.float64) for x in (states, actions, next_states, rewards))


# ---- registry and pairs ----------------------------------------------------------------


def test_pair_names_match_the_registry():
    assert tuple(PAIRS) == MUJOCO_PAIR_NAMES


def test_unknown_pair_lists_known_names():
    with pytest.raises(KeyError, match="reacher-3joints.*halfcheetah-stand"):
        pair("reacher-7joints")


def test_registration_is_idempotent():
    mujoco_pairs.register_envs()
    mujoco_pairs.register_envs()
    assert all(env_id in gym.registry for env_id in mujoco_pairs.ENV_SPECS)


@pytest.mark.parametrize("name", MUJOCO_PAIR_NAMES)
def test_pair_builds_and_dims_match_spaces(name):
    domain = pair(name)
    assert domain.name == name
    for make_env, obs_dim, act_dim in (
        (domain.make_source, domain.source_obs_dim, domain.source_act_dim),
        (domain.make_target, domain.target_obs_dim, domain.target_act_dim),
    ):
        env = make_env()
        assert env.observation_space.shape == (obs_dim,)
        assert env.action_space.shape == (act_dim,)
        env.close()


def test_issue_dims():
    """The dims the issue and DESIGN.md fix."""
    assert mujoco_pairs.env_dims("cdpc/HalfCheetah-3legs-v0") == (23, 9)
    assert mujoco_pairs.env_dims("cdpc/Reacher-3joints-v0") == (13, 3)
    assert mujoco_pairs.env_dims("cdpc/Reacher-obsreward-v0") == (10, 2)
    source_obs, source_act = mujoco_pairs.env_dims("cdpc/Walker2d-obsreward-v0")
    target_obs, target_act = mujoco_pairs.env_dims("cdpc/Walker2d-head-v0")
    assert target_obs > source_obs and target_act > source_act


# ---- every env: checker, seeding --------------------------------------------------------


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env_passes(env_id):
    env = make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker warns about the (stock) infinite obs bounds
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_same_seed_same_observations(env_id):
    runs = []
    for _ in range(2):
        env = make(env_id)
        obs, _ = env.reset(seed=11)
        sequence = [obs]
        for t in range(30):
            obs, *_ = env.step(sinusoid_controller(t, env.action_space.shape[0]))
            sequence.append(obs)
        runs.append(np.array(sequence))
        other, _ = env.reset(seed=12)
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0][0], other)


def test_render_headless_every_env():
    """One rgb_array frame of every env, in a fresh process so MUJOCO_GL takes effect."""
    script = textwrap.dedent(
        f"""
        import gymnasium as gym
        import cdpc.envs.mujoco_pairs
        for env_id in {ALL_IDS!r}:
            env = gym.make(env_id, render_mode="rgb_array", width=64, height=48)
            env.reset(seed=0)
            frame = env.render()
            assert frame.shape == (48, 64, 3) and frame.dtype.name == "uint8", (env_id, frame.shape)
            assert frame.std() > 0, env_id + ": blank frame"
            env.close()
        """
    )
    errors = []
    for backend in ("egl", "osmesa"):
        done = subprocess.run(
            [sys.executable, "-c", script], env={**os.environ, "MUJOCO_GL": backend},
            capture_output=True, text=True, timeout=120,
        )
        if done.returncode == 0:
            return
        errors.append(f"{backend}: {done.stderr[-800:]}")
    pytest.fail("headless rendering failed with every backend:\n" + "\n".join(errors))


# ---- source rewards ---------------------------------------------------------------------


@pytest.mark.parametrize("source_id", SOURCE_IDS + ["Reacher-v5"])
@pytest.mark.parametrize("policy", ["random", "sinusoid"])
def test_source_reward_equals_env_reward(source_id, policy):
    env = make(source_id)
    states, actions, next_states, rewards = rollout(env, 1000, seed=3, policy=policy)
    env.close()
    reward = reward_function(source_id)
    computed = reward(*(torch.from_numpy(x) for x in (states, actions, next_states)))
    assert computed.dtype == torch.float64 and computed.shape == (1000,)
    assert np.abs(computed.numpy() - rewards).max() <= 1e-5


@pytest.mark.parametrize("source_id", SOURCE_IDS)
def test_source_reward_is_batched_and_differentiable(source_id):
    obs_dim, act_dim = mujoco_pairs.env_dims(source_id)
    generator = torch.Generator().manual_seed(0)
    states = torch.randn(4, 5, obs_dim, generator=generator, dtype=torch.float64)
    next_states = torch.randn(4, 5, obs_dim, generator=generator, dtype=torch.float64)
    next_states[..., 0] = 1.2  # a healthy walker height, so the bonus is in the graph
    next_states.requires_grad_(True)
    actions = torch.rand(4, 5, act_dim, generator=generator, dtype=torch.float64)
    value = reward_function(source_id)(states, actions, next_states)
    assert value.shape == (4, 5)
    value.sum().backward()
    assert torch.isfinite(next_states.grad).all() and next_states.grad.abs().sum() > 0


def test_source_reward_rejects_wrong_shapes():
    reward = reward_function("cdpc/HalfCheetah-obsreward-v0")
    good_s, good_a = torch.zeros(3, 17), torch.zeros(3, 6)
    with pytest.raises(ValueError, match=r"states must have shape \(\.\.\., 17\)"):
        reward(torch.zeros(3, 16), good_a, good_s)
    with pytest.raises(ValueError, match=r"actions must have shape \(\.\.\., 6\)"):
        reward(good_s, torch.zeros(3, 9), good_s)
    with pytest.raises(ValueError, match="next_states must have the leading shape"):
        reward(good_s, good_a, torch.zeros(4, 17))
    with pytest.raises(KeyError, match="known source ids"):
        reward_function("Hopper-v5")


def test_halfcheetah_stand_reward_formula():
    env = make("cdpc/HalfCheetah-stand-v0")
    env.reset(seed=0)
    data = env.unwrapped.data
    for t in range(50):
        action = sinusoid_controller(t, 6)
        _, reward, *_ = env.step(action)
        expected = (0.7 + data.qpos[1]) + abs(np.sin(data.qpos[2])) - 0.1 * np.sum(np.square(action))
        assert reward == pytest.approx(expected, abs=1e-6)
    env.close()


# ---- set_state and simulate -------------------------------------------------------------

SIMULATED_IDS = SOURCE_IDS + ["cdpc/Reacher-4joints-v0", "cdpc/HalfCheetah-3legs-v0", "cdpc/Walker2d-head-v0"]


def transitions(env_id: str, steps: int = 200):
    """Random then controller transitions of env_id, from one env."""
    env = make(env_id)
    random_part = rollout(env, steps // 2, seed=5, policy="random")
    policy_part = rollout(env, steps // 2, seed=6, policy="sinusoid")
    return env, [np.concatenate(pair_of_parts) for pair_of_parts in zip(random_part, policy_part)]


@pytest.mark.parametrize("env_id", SIMULATED_IDS)
def test_set_state_round_trip(env_id):
    env, (states, _, next_states, _) = transitions(env_id)
    for obs in np.concatenate([states, next_states]):
        recovered = set_state(env, obs)
        if "Reacher" in env_id:  # cos(atan2(sin q, cos q)) == cos q up to one rounding
            np.testing.assert_allclose(recovered, obs, rtol=0, atol=1e-12)
        else:
            np.testing.assert_array_equal(recovered, obs)
    env.close()


@pytest.mark.parametrize("env_id", SIMULATED_IDS)
def test_simulate_equals_env_step(env_id):
    env, (states, actions, _, _) = transitions(env_id)
    batched = simulate(env, states, actions)
    stepped = []
    for state, action in zip(states, actions):
        set_state(env, state)
        stepped.append(env.step(action)[0])
    np.testing.assert_allclose(batched, np.array(stepped), rtol=0, atol=1e-12)
    env.close()


def test_simulate_matches_recorded_cheetah_transitions():
    """From recorded data (a warm start from the past differs): equal to solver tolerance."""
    env, (states, actions, next_states, _) = transitions("cdpc/HalfCheetah-obsreward-v0")
    np.testing.assert_allclose(simulate(env, states, actions), next_states, rtol=0, atol=1e-8)
    env.close()


def test_simulate_takes_torch_and_returns_torch():
    env = make("cdpc/Reacher-obsreward-v0")
    obs, _ = env.reset(seed=0)
    states = torch.tensor(np.stack([obs, obs]), dtype=torch.float32)
    actions = torch.zeros(2, 2)
    out = simulate(env, states, actions)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.float32 and out.shape == (2, 10)
    env.close()


def test_simulate_and_set_state_reject_wrong_shapes():
    env = make("cdpc/HalfCheetah-obsreward-v0")
    env.reset(seed=0)
    states, actions = np.zeros((4, 17)), np.zeros((4, 6))
    with pytest.raises(ValueError, match=r"states must have shape \(B, 17\)"):
        simulate(env, np.zeros((4, 18)), actions)
    with pytest.raises(ValueError, match=r"states must have shape \(B, 17\)"):
        simulate(env, np.zeros(17), actions)
    with pytest.raises(ValueError, match=r"actions must have shape \(B, 6\)"):
        simulate(env, states, np.zeros((4, 9)))
    with pytest.raises(ValueError, match=r"actions must have shape \(4, 6\) to match states"):
        simulate(env, states, np.zeros((3, 6)))
    with pytest.raises(ValueError, match="non-finite"):
        simulate(env, np.full((4, 17), np.nan), actions)
    with pytest.raises(ValueError, match=r"obs must have shape \(17,\)"):
        set_state(env, np.zeros(16))
    with pytest.raises(ValueError, match=r"obs must have shape \(17,\)"):
        set_state(env, np.zeros((2, 17)))
    env.close()
    with pytest.raises(ValueError, match="support Reacher, HalfCheetah and Walker2d"):
        BatchSimulator(gym.make("Hopper-v5"))


# ---- morphology -------------------------------------------------------------------------


@pytest.mark.parametrize("n_joints", [3, 4, 5, 6])
def test_reacher_morphology(n_joints):
    model = mujoco.MjModel.from_xml_path(morphology.reacher_xml(n_joints))
    assert model.nu == n_joints and model.nq == n_joints + 2
    assert [model.joint(i).name for i in range(model.njnt)][-2:] == ["target_x", "target_y"]
    assert model.jnt_limited[:n_joints].tolist() == [0] + [1] * (n_joints - 1)
    np.testing.assert_array_equal(model.jnt_range[1:n_joints], [[-3.0, 3.0]] * (n_joints - 1))
    np.testing.assert_array_equal(model.actuator_gear[:, 0], [200.0] * n_joints)
    for i in range(1, n_joints):
        np.testing.assert_allclose(model.body(f"body{i}").pos, [0.1, 0, 0])
    np.testing.assert_allclose(model.body("fingertip").pos, [0.11, 0, 0])
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # stretched arm: fingertip at 0.1 (n - 1) + 0.11
    assert data.body("fingertip").xpos[0] == pytest.approx(0.1 * (n_joints - 1) + 0.11)


def test_halfcheetah_3legs_morphology():
    model = mujoco.MjModel.from_xml_path(morphology.halfcheetah_3legs_xml())
    stock = mujoco.MjModel.from_xml_path(str(morphology.STOCK_ASSETS / "half_cheetah.xml"))
    assert (model.nq, model.nv, model.nu) == (stock.nq + 3, stock.nv + 3, stock.nu + 3)
    np.testing.assert_allclose(model.body("bthigh").pos, [-0.5, -0.06, 0])
    np.testing.assert_allclose(model.body("bthigh2").pos, [-0.5, 0.06, 0])
    for name in ("bthigh", "bshin", "bfoot"):
        np.testing.assert_array_equal(model.joint(name + "2").range, stock.joint(name).range)
        assert model.actuator(name + "2").gear[0] == stock.actuator(name).gear[0]
    assert model.body_mass.sum() == pytest.approx(14.0)


def test_walker_head_morphology():
    model = mujoco.MjModel.from_xml_path(morphology.walker_head_xml())
    neck = model.joint("neck_joint")
    assert model.nu == 7 and neck.id == model.njnt - 1
    np.testing.assert_allclose(neck.range, np.deg2rad([-45.0, 45.0]))
    assert model.body("head").mass[0] == pytest.approx(1000 * 4 / 3 * np.pi * 0.07**3)


def test_model_cache_reuses_files(tmp_path, monkeypatch):
    monkeypatch.setenv("CDPC_MODEL_CACHE", str(tmp_path))
    first = morphology.reacher_xml(3)
    assert morphology.reacher_xml(3) == first and first.startswith(str(tmp_path))
    assert len(list(tmp_path.iterdir())) == 1
    with pytest.raises(ValueError, match="n_joints"):
        morphology.reacher_xml(9)


def test_simulate_by_env_id_equals_by_env():
    env, (states, actions, _, _) = transitions("cdpc/Walker2d-obsreward-v0", steps=20)
    np.testing.assert_array_equal(
        simulate("cdpc/Walker2d-obsreward-v0", states, actions), simulate(env, states, actions)
    )
    env.close()


@pytest.mark.parametrize(
    "env_id, stock_id, same_obs",
    [
        ("cdpc/HalfCheetah-obsreward-v0", "HalfCheetah-v5", slice(None)),
        ("cdpc/HalfCheetah-stand-v0", "HalfCheetah-v5", slice(None)),
        ("cdpc/Walker2d-obsreward-v0", "Walker2d-v5", slice(None)),
        ("cdpc/Reacher-obsreward-v0", "Reacher-v5", slice(0, 8)),  # all but fingertip - target
    ],
)
def test_same_model_envs_follow_stock_dynamics(env_id, stock_id, same_obs):
    """The source variants and HalfCheetah-stand change rewards (Reacher: kinematics), not physics."""
    ours, stock = make(env_id), make(stock_id)
    obs_ours, _ = ours.reset(seed=4)
    obs_stock, _ = stock.reset(seed=4)
    np.testing.assert_array_equal(obs_ours, obs_stock)
    for t in range(200):
        action = sinusoid_controller(t, 6 if "Reacher" not in env_id else 2)
        obs_ours, _, terminated_ours, _, _ = ours.step(action)
        obs_stock, _, terminated_stock, _, _ = stock.step(action)
        np.testing.assert_array_equal(obs_ours[same_obs], obs_stock[same_obs])
        assert terminated_ours == terminated_stock
        if terminated_ours:
            break
    ours.close()
    stock.close()


@pytest.mark.parametrize("name", MUJOCO_PAIR_NAMES)
def test_pair_source_reward_is_its_source_ids(name):
    domain = pair(name)
    assert domain.source_reward is reward_function(domain.source_id)


def test_simulate_clamps_out_of_range_actions_like_env_step():
    env, (states, actions, _, _) = transitions("cdpc/HalfCheetah-obsreward-v0", steps=40)
    actions = 3.0 * actions  # MuJoCo clamps controls to ctrlrange in both paths
    stepped = []
    for state, action in zip(states, actions):
        set_state(env, state)
        stepped.append(env.unwrapped.step(action)[0])
    np.testing.assert_allclose(simulate(env, states, actions), np.array(stepped), rtol=0, atol=1e-12)
    env.close()


def test_pair_env_ids_table_matches_every_family():
    from cdpc.envs import pair
    from cdpc.envs.pairs import PAIR_ENV_IDS, PAIR_NAMES

    for name in PAIR_NAMES:
        p = pair(name)
        assert PAIR_ENV_IDS[name] == (p.source_id, p.target_id)


def test_the_pair_table_imports_no_simulator():
    # config validates params against the table: it must not pay for mujoco or robosuite
    code = ("import sys, cdpc.envs.pairs, cdpc.config; "
            "print(sorted(m for m in sys.modules if m.startswith(('cdpc.envs.', 'mujoco', 'robosuite'))))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert ast.literal_eval(loaded) == ["cdpc.envs.families", "cdpc.envs.pairs"]


def test_make_env_by_key_and_unknown_env():
    from cdpc.envs import make_env

    env = make_env("Reacher-3joints-v0")
    assert env.observation_space.shape == (13,)
    env.close()
    with pytest.raises(KeyError, match="known envs"):
        make_env("Reacher-9joints-v0")
