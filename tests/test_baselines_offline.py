"""Tests of the offline baselines' parts: the reward model, offline SAC, the SAC-Off-TR rewards.

Small on purpose (a synthetic dataset of short episodes, 200 real Reacher-3joints steps,
a few dozen SAC gradient steps with small networks), so the file runs in seconds.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cdpc.losses import preference_loss

from cdpc.baselines import offline_sac
from cdpc.baselines import (
    RewardModel,
    predicted_rewards,
    train_offline_sac,
    train_reward_model,
)
from cdpc.baselines.sac_off_tr import true_reward_transitions
from cdpc.data import (
    TargetDataset,
    collect_episodes,
    load_learner_dataset,
    make_preferences,
    read_true_rewards,
    write_dataset,
)
from cdpc.data.arrays import flat_layout
from cdpc.threads import torch_threads
from conftest import section

ENV = "cdpc/Reacher-3joints-v0"
SMALL_SAC = section("experts.sac", batch_size=32, net_arch=[32, 32])


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """One intra-op thread, as the stages use: on a busy 2-core machine two make these
    small networks some 20x slower (1.5 s vs 31 s for the reward-model fixture)."""
    with torch_threads(1):
        yield


# ------------------------------------------------------------------ the reward model


def hidden_reward(next_states: np.ndarray) -> np.ndarray:
    """The synthetic task's per-step reward, known to the test only: -|s'|_1."""
    return -np.abs(next_states).sum(axis=-1)


@pytest.fixture(scope="module")
def synthetic():
    """Random-walk episodes of varied length and drift, so returns spread widely."""
    rng = np.random.default_rng(0)
    observations, actions, lengths = [], [], []
    for _ in range(60):
        length = int(rng.integers(8, 16))
        step_actions = rng.uniform(-1, 1, size=(length, 2))
        drift = rng.normal(0, 0.3, size=3)
        steps = 0.2 * np.pad(step_actions, ((0, 0), (0, 1))) + drift
        start = rng.normal(0, 0.5, size=3)
        observations.append(np.vstack([start, start + np.cumsum(steps, axis=0)]))
        actions.append(step_actions)
        lengths.append(length)
    terminations = [np.zeros(n, bool) for n in lengths]
    dataset = TargetDataset(env_id="synthetic", **flat_layout({
        "observations": observations, "actions": actions, "terminations": terminations,
        "truncations": [np.r_[np.zeros(n - 1, bool), True] for n in lengths]}))
    returns = np.array([hidden_reward(o[1:]).sum() for o in observations])
    settings = section("preferences", n_pairs=300, n_heldout_pairs=100, heldout_fraction=0.3,
                       equal_threshold=0.05 * returns.std(), seed=1)
    labels = make_preferences(returns, settings)
    model, losses = train_reward_model(dataset, labels, iterations=400, batch_pairs=32, lr=1e-3, seed=2,
                                       hidden=(64, 64), progress=False)
    return dataset, labels, returns, model, losses


def predicted_returns(model, dataset) -> np.ndarray:
    per_step = predicted_rewards(model, dataset.transitions)
    return np.bincount(dataset.transitions.episode_index, weights=per_step, minlength=dataset.n_episodes)


def test_reward_model_ranks_heldout_pairs(synthetic):
    dataset, labels, returns, model, losses = synthetic
    assert (labels.train().label == 0.5).any(), "the fixture should exercise equal labels"
    assert np.isfinite(losses).all() and losses[-50:].mean() < losses[:50].mean()
    heldout = labels.heldout_pairs()
    strict = heldout.label != 0.5
    predicted = predicted_returns(model, dataset)
    agrees = (predicted[heldout.first] > predicted[heldout.second]) == (heldout.label == 1.0)
    assert agrees[strict].mean() > 0.8


def test_equal_labels_pull_returns_together():
    first = torch.tensor([1.0, -2.0], requires_grad=True)
    second = torch.tensor([1.0, 3.0], requires_grad=True)
    preference_loss(first, second, torch.tensor([0.5, 0.5])).backward()
    assert first.grad[0] == 0 and second.grad[0] == 0  # equal returns: the optimum of an "equal" label
    assert first.grad[1] < 0 < second.grad[1]  # first lower: raise it, lower the second


def test_reward_model_round_trips_and_is_deterministic(synthetic, tmp_path):
    dataset, labels, _, model, _ = synthetic
    model.save(tmp_path / "reward.pt")
    loaded = RewardModel.load(tmp_path / "reward.pt")
    assert np.array_equal(predicted_rewards(loaded, dataset.transitions), predicted_rewards(model, dataset.transitions))
    again, _ = train_reward_model(dataset, labels, iterations=5, seed=2, hidden=(64, 64), progress=False)
    twice, _ = train_reward_model(dataset, labels, iterations=5, seed=2, hidden=(64, 64), progress=False)
    assert np.array_equal(predicted_rewards(again, dataset.transitions), predicted_rewards(twice, dataset.transitions))


def test_reward_model_refuses_anything_but_the_learner_view(synthetic):
    dataset, labels, *_ = synthetic
    with pytest.raises(TypeError, match="TargetDataset"):
        train_reward_model(dataset.transitions, labels, iterations=1, seed=0, progress=False)


# ------------------------------------------------------------------ offline SAC


@pytest.fixture(scope="module")
def reacher_data():
    """200 random Reacher-3joints steps as the learner sees them, one step marked terminal."""
    episodes = collect_episodes(ENV, None, transitions=200, expert_ratio=0.0, seed=5, progress=False)
    layout = flat_layout({name: [getattr(e, name) for e in episodes]
                          for name in ("observations", "actions", "terminations", "truncations")})
    # Reacher never terminates; mark one step so the test can tell terminations from truncations.
    layout["terminations"] = layout["terminations"].copy()
    layout["terminations"][7] = True
    dataset = TargetDataset(env_id=ENV, **layout)
    rewards = np.random.default_rng(0).normal(size=dataset.n_transitions)
    return dataset, rewards


offline_sac_make_env = offline_sac.make_env  # the real one, before a test patches it


def guarded_make_env(*args, **kwargs):
    """make_env, but the env raises if anything resets or steps it."""
    env = offline_sac_make_env(*args, **kwargs)

    def refuse(*_args, **_kwargs):
        raise AssertionError("offline SAC touched the env")

    env.step, env.reset = refuse, refuse
    return env


def actor_weights(model) -> list[bytes]:
    return [p.detach().cpu().numpy().tobytes() for p in model.actor.parameters()]


def test_offline_sac_learns_from_the_buffer_only(reacher_data, monkeypatch):
    dataset, rewards = reacher_data
    monkeypatch.setattr(offline_sac, "make_env", guarded_make_env)
    steps = dataset.transitions
    runs = [train_offline_sac(ENV, steps, rewards, gradient_steps=30, sac=SMALL_SAC, seed=4, progress=False,
                              device="cpu") for _ in range(2)]
    model = runs[0]
    buffer = model.replay_buffer
    assert buffer.buffer_size == dataset.n_transitions and buffer.full
    assert np.array_equal(buffer.observations[:, 0], steps.states)
    assert np.array_equal(buffer.next_observations[:, 0], steps.next_states)
    # Stored rescaled to [-1, 1], as SB3 stores actions; Reacher's bounds are [-1, 1] already,
    # so only float32 round-off of the rescaling remains.
    np.testing.assert_allclose(buffer.actions[:, 0], steps.actions, atol=1e-6)
    np.testing.assert_allclose(model.policy.unscale_action(buffer.actions[:, 0]), steps.actions, atol=1e-6)
    assert np.array_equal(buffer.rewards[:, 0], rewards.astype(np.float32))
    # done = termination only: the truncated last step of each episode still bootstraps.
    assert np.array_equal(buffer.dones[:, 0], steps.terminations.astype(np.float32))
    assert steps.truncations.any() and not buffer.dones[:, 0][steps.truncations].any()
    assert model._n_updates == 30 and model.num_timesteps == 0
    assert actor_weights(runs[0]) == actor_weights(runs[1])
    fresh = train_offline_sac(ENV, steps, rewards, gradient_steps=1, sac=SMALL_SAC, seed=4, progress=False,
                              device="cpu")
    assert actor_weights(fresh) != actor_weights(model)  # the 30 steps did change the actor


def test_offline_sac_rejects_mismatched_rewards(reacher_data):
    dataset, rewards = reacher_data
    with pytest.raises(ValueError, match="rewards must have shape"):
        train_offline_sac(ENV, dataset.transitions, rewards[:-1], gradient_steps=1, sac=SMALL_SAC, seed=0,
                          progress=False, device="cpu")


# ------------------------------------------------------------------ SAC-Off-TR's rewards


def test_true_reward_transitions_follow_the_transition_order(tmp_path):
    episodes = collect_episodes(ENV, None, transitions=120, expert_ratio=0.0, seed=3, progress=False)
    path = write_dataset(tmp_path / "target", episodes, env_id=ENV, metadata={"seed": 3})
    rewards = true_reward_transitions(path)
    assert np.array_equal(rewards, np.concatenate(read_true_rewards(path)))
    assert np.array_equal(rewards, np.concatenate([e.rewards for e in episodes]).astype(np.float64))
    assert rewards.shape == (load_learner_dataset(path).n_transitions,)


def test_bc_top_clones_the_episodes_the_ranking_puts_first():
    """BC-top-X% fits the actions of the best-ranked episodes only, whatever the others did."""
    from cdpc.baselines.bc_top import clone_top_fraction

    rng = np.random.default_rng(0)
    episodes, steps = 10, 12
    good = np.arange(episodes) < 3  # the ranking puts episodes 0, 1, 2 first
    fields = {"observations": [rng.normal(size=(steps + 1, 4)) for _ in range(episodes)],
              "actions": [np.full((steps, 2), 0.5 if g else -0.5) for g in good],
              "terminations": [np.zeros(steps, bool)] * episodes, "truncations": [np.ones(steps, bool)] * episodes}
    target = TargetDataset(env_id="toy", **flat_layout(fields))
    ranking = np.where(good, 1.0, 0.0) + 0.01 * np.arange(episodes)[::-1]
    with torch_threads(1):
        policy, losses = clone_top_fraction(target, ranking, 0.3, low=-1.0, high=1.0, iterations=300,
                                            batch_size=16, seed=0, progress=False)
    assert losses[-1] < losses[0]
    np.testing.assert_allclose(policy.act(target.observations), 0.5, atol=0.05)
    with pytest.raises(ValueError, match="ranking must score the 10 episodes"):
        clone_top_fraction(target, ranking[:5], 0.3, low=-1.0, high=1.0, iterations=1, batch_size=4, seed=0)
    with pytest.raises(TypeError, match="TargetDataset"):
        clone_top_fraction(fields, ranking, 0.3, low=-1.0, high=1.0, iterations=1, batch_size=4, seed=0)
