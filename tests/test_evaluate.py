"""Evaluation: preference accuracy, normalised score, intervals, reference policies, fresh seeds."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from cdpc import evaluate
from cdpc.data import PreferenceLabels, TargetDataset
from cdpc.data import PaddedEpisodes
from cdpc.experts import evaluate_returns
from conftest import section


class FirstCoordinate(nn.Module):
    """A 'decoder' that keeps the first target coordinate as the source state (d_src = 1)."""

    def forward(self, target):
        return target[..., :1]


def _reward(states, actions, next_states):
    return next_states[..., 0]


def _dataset(values: list[list[float]]) -> TargetDataset:
    obs = np.concatenate([np.array(v, dtype=np.float32)[:, None] for v in values])
    n = sum(len(v) - 1 for v in values)
    return TargetDataset(env_id="toy", observations=obs, actions=np.zeros((n, 1), np.float32),
                         terminations=np.zeros(n, bool), truncations=np.zeros(n, bool),
                         episode_lengths=np.array([len(v) - 1 for v in values]))


def _labels(first, second, label) -> PreferenceLabels:
    n = len(first)
    return PreferenceLabels(first=np.array(first), second=np.array(second), label=np.array(label, dtype=float),
                            heldout=np.ones(n, bool), n_trajectories=4, settings=section("preferences", n_pairs=1))


def test_preference_accuracy_by_hand():
    # returns under the identity decoding: 3, 1, 2, 0 (sum of next states)
    episodes = PaddedEpisodes(_dataset([[0, 1, 2], [0, 0, 1], [0, 2, 0], [0, 0, 0]]))
    # pairs: 0>1 right, 2>3 right, 3>0 wrong, 1>2 wrong, and an equal label that is skipped
    labels = _labels([0, 2, 3, 1, 0], [1, 3, 0, 2, 2], [1, 1, 1, 1, 0.5])
    assert evaluate.preference_accuracy(FirstCoordinate(), episodes, labels, _reward, 1, gamma=1.0) == 0.5
    flipped = _labels([0, 2, 3, 1], [1, 3, 0, 2], [0, 0, 0, 0])
    assert evaluate.preference_accuracy(FirstCoordinate(), episodes, flipped, _reward, 1, gamma=1.0) == 0.5
    only_right = _labels([0, 2], [1, 3], [1, 0.0 + 1])
    assert evaluate.preference_accuracy(FirstCoordinate(), episodes, only_right, _reward, 1, gamma=1.0) == 1.0
    with pytest.raises(ValueError, match="strictly"):
        evaluate.preference_accuracy(FirstCoordinate(), episodes, _labels([0], [1], [0.5]), _reward, 1, 1.0)


def test_normalized_score():
    assert evaluate.normalized_score(-10.0, random_return=-60.0, expert_return=-5.0) == pytest.approx(50 / 55)
    np.testing.assert_allclose(evaluate.normalized_score([-60.0, -5.0], -60.0, -5.0), [0.0, 1.0])
    with pytest.raises(ValueError, match="undefined"):
        evaluate.normalized_score(1.0, 2.0, 2.0)


def test_random_policy_is_reproducible_per_episode():
    policy = evaluate.RandomPolicy([-1, -1], [1, 1])
    policy.reset(7)
    a = [policy(None) for _ in range(3)]
    policy.reset(7)
    assert np.array_equal(a, [policy(None) for _ in range(3)])
    assert all(((x >= -1) & (x <= 1)).all() for x in a)
    assert np.array_equal(evaluate.zero_policy(3)(None), np.zeros(3))


def test_evaluation_and_validation_episodes_differ_and_are_reproducible():
    zero = evaluate.zero_policy(3)
    test = evaluate.episode_returns(zero, "cdpc/Reacher-3joints-v0", 2)
    assert np.array_equal(test, evaluate.episode_returns(zero, "cdpc/Reacher-3joints-v0", 2))
    assert np.array_equal(test, evaluate_returns(zero, "cdpc/Reacher-3joints-v0", 2, evaluate.EVALUATION_SEED))
    validation = evaluate.episode_returns(zero, "cdpc/Reacher-3joints-v0", 2, validation=True)
    assert not np.array_equal(test, validation)
    short = evaluate.episode_returns(zero, "cdpc/Reacher-3joints-v0", 1, max_episode_steps=5)
    assert short[0] > test[0]  # 5 steps of negative reward instead of 50


def test_a_stateful_policy_is_reset_before_every_episode():
    class Counting:
        def __init__(self):
            self.seeds = []

        def reset(self, seed):
            self.seeds.append(seed)

        def __call__(self, obs):
            return np.zeros(3, np.float32)

    policy = Counting()
    evaluate.episode_returns(policy, "cdpc/Reacher-3joints-v0", 3, max_episode_steps=2)
    assert policy.seeds == [evaluate.EVALUATION_SEED + i for i in range(3)]
