"""Tests of DCC, CMD and their shared parts (cdpc.baselines.correspondence, dcc, cmd, permuted).

Small on purpose: a synthetic source system with a known, exact forward model, episodes of
one step, maps of 64 units, a few hundred steps. The recovery test is the "no CII" case:
the target is the source with permuted state and action coordinates, so the right state
map is known.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch import nn

from cdpc import config
from cdpc.baselines import correspondence as corr
from cdpc.baselines.cmd import train_cmd
from cdpc.baselines.dcc import checkpoint_iterations, train_dcc
from cdpc.baselines.permuted import (
    PermutedObservation,
    correspondence_error,
    permuted_dataset,
    random_permutations,
    reacher_mirror,
)
from cdpc.data import Episode, SourceDataset, TargetDataset
from cdpc.data.arrays import flat_layout
from cdpc.models import MLPMap
from cdpc.threads import torch_threads
from conftest import section

STATE_PERMUTATION, ACTION_PERMUTATION = np.array([2, 0, 1]), np.array([1, 0])
B = np.array([[0.5, 0.0], [0.0, 0.5], [0.3, -0.3]])


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    with torch_threads(1):
        yield


# ------------------------------------------------------------------ a synthetic no-CII case


def synthetic_step(states, actions, lib=np):
    """A nonlinear source system whose only symmetry-free fit is the truth.

    Each coordinate is driven by a different function of another one (sin, cos, square), so
    no permutation, sign flip or rescaling of the coordinates maps its trajectories onto
    trajectories; a linear system would not do (any polynomial in A commutes with A).
    """
    s0, s1, s2 = states[:, 0], states[:, 1], states[:, 2]
    drift = lib.stack([0.8 * s0 + 0.5 * lib.sin(2 * s1), 0.7 * s1 + 0.4 * lib.cos(s2), 0.6 * s2 + 0.3 * s0 ** 2], 1)
    return drift + actions @ (torch.as_tensor(B, dtype=torch.float32) if lib is torch else B).T


class ExactSourceModel(nn.Module):
    """The synthetic system's exact step, shaped like an ensemble of one member: [1, B, d]."""

    state_dim, action_dim = 3, 2

    def forward(self, states, actions):
        return synthetic_step(states, actions, lib=torch)[None]


def synthetic_transitions(n: int, seed: int):
    """i.i.d. states uniform in [-1.5, 1.5]³ (identical marginals: the adversarial term alone
    cannot tell coordinates apart), uniform actions, one-step episodes."""
    rng = np.random.default_rng(seed)
    states = rng.uniform(-1.5, 1.5, size=(n, 3))
    actions = rng.uniform(-1.0, 1.0, size=(n, 2))
    return states, actions, synthetic_step(states, actions)


def one_step_fields(states, actions, next_states) -> dict:
    n = len(states)
    return flat_layout({"observations": list(np.stack([states, next_states], 1)), "actions": list(actions[:, None]),
                        "terminations": [np.zeros(1, bool)] * n, "truncations": [np.ones(1, bool)] * n})


@pytest.fixture(scope="module")
def synthetic():
    """Source data (seed 0) and, from independent draws (seed 1), the permuted target data."""
    states, actions, next_states = synthetic_transitions(4000, seed=0)
    source = SourceDataset(env_id="synthetic", **one_step_fields(states, actions, next_states),
                           rewards=np.zeros(len(states)), behaviour=np.array(["random"] * len(states)))
    states, actions, next_states = synthetic_transitions(4000, seed=1)
    target = TargetDataset(env_id="synthetic", **one_step_fields(
        states[:, STATE_PERMUTATION], actions[:, ACTION_PERMUTATION], next_states[:, STATE_PERMUTATION]))
    return source, target


SMALL = dict(batch_size=64, lr=1e-3, hidden=[64, 64], action_hidden=[32, 32], discriminator_hidden=[32, 32])


def dcc_settings(**overrides) -> config.DCCParams:
    return section("dcc", **overrides)


def cmd_settings(**overrides) -> config.CMDParams:
    return section("cmd", **overrides)


# ------------------------------------------------------------------ losses by hand


def test_lsgan_losses_match_hand_computation():
    real, fake = torch.tensor([1.0, 0.5]), torch.tensor([0.0, 2.0])
    # ½·[mean((0, -0.5)²) + mean((0, 2)²)] = ½·[0.125 + 2] = 1.0625
    assert corr.lsgan_discriminator_loss(real, fake).item() == pytest.approx(1.0625)
    # mean((-1, 1)²) = 1
    assert corr.lsgan_generator_loss(fake).item() == pytest.approx(1.0)
    assert corr.lsgan_discriminator_loss(torch.ones(3), torch.zeros(3)).item() == 0.0


def test_dynamics_cycle_loss_is_l1_of_the_model_step():
    step = lambda s, a: s + a  # noqa: E731
    states, actions = torch.tensor([[1.0, 2.0]]), torch.tensor([[0.5, -1.0]])
    next_states = torch.tensor([[1.0, 3.0]])
    # step = (1.5, 1.0); |(0.5, -2.0)| → mean 1.25; with scale (1, 4): mean(0.5, 0.5) = 0.5
    assert corr.dynamics_cycle_loss(step, states, actions, next_states).item() == pytest.approx(1.25)
    scaled = corr.dynamics_cycle_loss(step, states, actions, next_states, scale=torch.tensor([1.0, 4.0]))
    assert scaled.item() == pytest.approx(0.5)


def test_action_cycle_loss_adds_both_cycles():
    double, third = (lambda a: 2 * a), (lambda a: a / 3)  # P(H(a)) = 2a/3, H(P(a)) = 2a/3
    source_actions, target_actions = torch.tensor([[3.0]]), torch.tensor([[-6.0]])
    # |2 - 3| + |-4 + 6| = 1 + 2
    assert corr.action_cycle_loss(double, third, source_actions, target_actions).item() == pytest.approx(3.0)
    identity = lambda a: a  # noqa: E731
    assert corr.action_cycle_loss(identity, identity, source_actions, target_actions).item() == 0.0


def test_correspondence_error_scale_and_symmetry():
    states = np.random.default_rng(0).normal(size=(500, 3)) * [1.0, 10.0, 0.1]
    unpermute = np.argsort(STATE_PERMUTATION)
    truth = lambda x: torch.as_tensor(x)[:, unpermute]  # noqa: E731
    mean = lambda x: torch.as_tensor(states.mean(0), dtype=torch.float32).expand(len(x), 3)  # noqa: E731
    assert correspondence_error(truth, states, STATE_PERMUTATION) < 1e-10
    assert correspondence_error(mean, states, STATE_PERMUTATION) == pytest.approx(1.0, abs=1e-4)
    mirrored = lambda x: truth(x) * torch.tensor([1.0, -1.0, 1.0])  # noqa: E731
    assert correspondence_error(mirrored, states, STATE_PERMUTATION) > 1.0
    assert correspondence_error(mirrored, states, STATE_PERMUTATION, symmetries=[[1, -1, 1]]) < 1e-10
    assert reacher_mirror(2).tolist() == [1, 1, -1, -1, 1, -1, -1, -1, 1, -1]


# ------------------------------------------------------------------ firewall, settings


def test_training_refuses_source_data_as_target(synthetic, tmp_path):
    source, _ = synthetic
    for train, settings in ((train_dcc, dcc_settings(rounds=1, steps_per_round=1)), (train_cmd, cmd_settings(steps=1))):
        with pytest.raises(TypeError, match="target must be the learner's TargetDataset"):
            train(source, source, ExactSourceModel(), settings, seed=0, out_dir=tmp_path, progress=False)


def test_settings_name_the_bad_field():
    def validate(name: str, **bad):
        return config.validate_section(name, {**dataclasses.asdict(section(name)), **bad})

    with pytest.raises(config.ParamsError, match="dcc.steps_per_round = 0"):
        validate("dcc", steps_per_round=0)
    with pytest.raises(config.ParamsError, match="cmd.dynamics_weight = -1.0"):
        validate("cmd", dynamics_weight=-1.0)
    with pytest.raises(config.ParamsError, match=r"dcc.hidden = \[\]"):
        validate("dcc", hidden=[])
    with pytest.raises(TypeError, match="params section dcc"):
        train_dcc(None, None, None, cmd_settings(), seed=0, out_dir="unused")


# ------------------------------------------------------------------ checkpoints and resume


def map_weights(result) -> list[torch.Tensor]:
    maps = (result.state_map, result.source_action_map, result.target_action_map)
    return [p for m in maps for p in m.state_dict().values()]


@pytest.mark.parametrize("method", ["dcc", "cmd"])
def test_killed_run_resumes_bit_identically(synthetic, tmp_path, monkeypatch, method):
    source, target = synthetic
    train, settings = {"dcc": (train_dcc, dcc_settings(rounds=1, steps_per_round=4, checkpoint_every=3, **SMALL)),
                       "cmd": (train_cmd, cmd_settings(steps=8, checkpoint_every=3, **SMALL))}[method]
    whole = train(target, source, ExactSourceModel(), settings, seed=3, out_dir=tmp_path / "whole", progress=False)
    assert checkpoint_iterations(tmp_path / "whole") == [0, 3, 6, 8]
    assert list(whole.log["step"]) == list(range(1, 9)) and (tmp_path / "whole" / "training_log.csv").exists()

    calls = {"n": 0}
    real_loss = corr.dynamics_cycle_loss

    def killed_at_step_5(*args, **kwargs):  # dies after the checkpoint at 3, mid-way to 6
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(corr, "dynamics_cycle_loss", killed_at_step_5)
    with pytest.raises(KeyboardInterrupt):
        train(target, source, ExactSourceModel(), settings, seed=3, out_dir=tmp_path / "killed", progress=False)
    assert checkpoint_iterations(tmp_path / "killed") == [0, 3]
    monkeypatch.setattr(corr, "dynamics_cycle_loss", real_loss)
    resumed = train(target, source, ExactSourceModel(), settings, seed=3, out_dir=tmp_path / "killed", progress=False)
    assert all(torch.equal(a, b) for a, b in zip(map_weights(whole), map_weights(resumed)))
    assert whole.log.equals(resumed.log)
    loaded = corr.load_result(tmp_path / "killed")
    assert all(torch.equal(a, b) for a, b in zip(map_weights(loaded), map_weights(resumed)))
    assert np.allclose(loaded.log["dynamics"], resumed.log["dynamics"], rtol=1e-5)


# ------------------------------------------------------------------ recovery of a known correspondence


def test_dcc_recovers_a_permutation_through_the_dynamics(synthetic, tmp_path):
    source, target = synthetic
    settings = dcc_settings(rounds=2, steps_per_round=400, checkpoint_every=10_000, **SMALL)
    states = synthetic_transitions(2000, seed=5)[0]
    result = train_dcc(target, source, ExactSourceModel(), settings, seed=0, out_dir=tmp_path / "dcc", progress=False)
    untrained = MLPMap.load(tmp_path / "dcc" / "checkpoints" / "state_map_00000.pt")
    assert correspondence_error(untrained, states, STATE_PERMUTATION) > 0.5
    assert correspondence_error(result.state_map, states, STATE_PERMUTATION) < 0.25
    # the action map found the action permutation: P(a_tar)_i follows the true source action a_src_i
    source_actions = np.random.default_rng(6).uniform(-1, 1, size=(1000, 2))
    with torch.no_grad():
        mapped = result.source_action_map(torch.as_tensor(source_actions[:, ACTION_PERMUTATION],
                                                          dtype=torch.float32)).numpy()
    correlations = np.corrcoef(mapped.T, source_actions.T)[:2, 2:]
    assert correlations.diagonal().min() > 0.8 and np.abs(correlations - np.diag(correlations.diagonal())).max() < 0.5


def test_adversarial_term_alone_does_not_identify_it(synthetic, tmp_path):
    """The negative control: without the dynamics cycle the same run does not find the truth."""
    source, target = synthetic
    settings = dcc_settings(rounds=2, steps_per_round=400, checkpoint_every=10_000, dynamics_weight=0.0, **SMALL)
    result = train_dcc(target, source, ExactSourceModel(), settings, seed=0, out_dir=tmp_path / "gan", progress=False)
    assert correspondence_error(result.state_map, synthetic_transitions(2000, seed=5)[0], STATE_PERMUTATION) > 0.5


# ------------------------------------------------------------------ the permuted env


def test_permuted_wrapper_and_dataset_agree():
    import gymnasium as gym

    from cdpc.baselines.correspondence import MappedSourcePolicy

    env = PermutedObservation(gym.make("Pendulum-v1"), [2, 0, 1], [0])
    obs, _ = env.reset(seed=0)
    plain = gym.make("Pendulum-v1")
    plain_obs, _ = plain.reset(seed=0)
    assert np.allclose(obs, plain_obs[[2, 0, 1]])
    obs_permutation, action_permutation = random_permutations(10, 2, seed=0)
    assert not (obs_permutation == np.arange(10)).all() and (action_permutation == [1, 0]).all()
    episode = Episode(observations=np.arange(6.0).reshape(2, 3), actions=np.array([[1.0, 2.0]]),
                      rewards=np.zeros(1), terminations=np.zeros(1, bool), truncations=np.ones(1, bool),
                      behaviour="random", seed=0)
    dataset = permuted_dataset([episode], [2, 0, 1], [1, 0])
    assert dataset.observations.tolist() == [[2, 0, 1], [5, 3, 4]] and dataset.actions.tolist() == [[2, 1]]
    with pytest.raises(ValueError, match="obs_permutation"):
        permuted_dataset([episode], [0, 0, 1], [1, 0])
    assert callable(MappedSourcePolicy.reset)


def test_permuted_check_on_reacher_at_toy_scale(tmp_path):
    """The whole check on Reacher with an untrained SAC as π_src: training, measures, the truth (~10 s)."""
    from stable_baselines3 import SAC

    from cdpc.baselines.correspondence import new_maps
    from cdpc.baselines.permuted import PermutedCheck
    from cdpc.envs import make_env

    env = make_env("cdpc/Reacher-obsreward-v0")
    expert = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")
    env.close()
    check = PermutedCheck("cdpc/Reacher-obsreward-v0", expert, transitions=300, expert_ratio=0.2, seed=0,
                          source_model_iterations=5, eval_episodes=1, symmetries=[reacher_mirror(2)], progress=False)
    assert sorted(check.obs_permutation) == list(range(10)) and np.isfinite(check.expert_return)
    result = check.train(dcc_settings(rounds=1, steps_per_round=5, checkpoint_every=100), tmp_path / "dcc")
    measured = check.measure(result.state_map, result.target_action_map)
    assert np.isfinite([measured["correspondence_error"], measured["mapped_return"]]).all()
    assert len(measured["per_coordinate_error"]) == 10 and len(result.log) == 10

    # the positive controls: maps fitted to the known truth are (nearly) exact, a swap is not
    truth = check.truth_maps((32, 32), (16, 16), steps=1500)
    swapped = check.truth_maps((32, 32), (16, 16), swapped_pairs=[(6, 7)], steps=1500)
    exact = check.measure(truth.state_map, truth.target_action_map)
    assert exact["correspondence_error"] < 0.15
    wrong = check.measure(swapped.state_map, swapped.target_action_map)["per_coordinate_error"]
    assert wrong[6] > 0.5 and wrong[7] > 0.5 and max(wrong[:6]) < 0.3
    random_maps = new_maps(check.target, check.source, (32, 32), (16, 16), seed=1)
    assert check.objective(truth)["action_cycle"] < 0.1 * check.objective(random_maps)["action_cycle"]
    exact = check.exact_maps()
    assert check.measure(exact.state_map, exact.target_action_map)["correspondence_error"] < 1e-10
    assert check.objective(exact)["action_cycle"] < 1e-6
    # and training can start from given maps
    started = check.train(dcc_settings(rounds=1, steps_per_round=2, checkpoint_every=100, hidden=[32, 32],
                                       action_hidden=[16, 16]), tmp_path / "from_truth", initial_maps=truth)
    assert check.measure(started.state_map, started.target_action_map)["correspondence_error"] < 0.2


def test_reacher_symmetries_are_turns_and_mirrors_of_the_scene():
    """A turned (and mirrored) Reacher state, set in the simulator, gives the transformed observation."""
    import mujoco

    from cdpc.baselines.permuted import reacher_symmetries
    from cdpc.envs import make_env

    env = make_env("cdpc/Reacher-obsreward-v0").unwrapped
    env.reset(seed=0)
    qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
    qpos[:2], qvel[:2] = [0.3, -0.8], [1.0, 2.0]
    env.set_state(qpos, qvel)
    mujoco.mj_kinematics(env.model, env.data)
    observation = env._get_obs()[None]
    angles = 8
    symmetries = reacher_symmetries(2, angles=angles)
    assert len(symmetries) == 2 * angles - 1
    theta = 2 * np.pi * 3 / angles
    turn = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    for mirrored, symmetry in ((False, symmetries[5]), (True, symmetries[6])):
        q, v = qpos.copy(), qvel.copy()
        if mirrored:
            q[:2], v[:2], q[3] = -q[:2], -v[:2], -q[3]
        q[0] += theta
        q[2:4] = turn @ q[2:4]
        env.set_state(q, v)
        mujoco.mj_kinematics(env.model, env.data)
        assert np.abs(symmetry(observation)[0] - env._get_obs()).max() < 1e-6
    env.close()
