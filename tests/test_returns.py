"""The decoded source return (cdpc.returns): by hand, with its mask, discount and checks."""

from __future__ import annotations

import pytest
import torch

from cdpc.envs.source_rewards import reacher_reward
from cdpc.returns import decoded_source_return, discounted_return


def test_discounted_return_by_hand():
    rewards = torch.tensor([[1.0, 2.0, 3.0]])
    assert discounted_return(rewards, 0.5).item() == pytest.approx(1 + 2 * 0.5 + 3 * 0.25)
    assert discounted_return(rewards, 1.0).item() == pytest.approx(6.0)
    with pytest.raises(ValueError, match="gamma"):
        discounted_return(rewards, 1.5)


def test_the_source_reward_of_each_step_with_zero_actions():
    states = torch.zeros(2, 4, 10, dtype=torch.float64)
    states[..., 8] = 0.3  # fingertip − target x: distance 0.3 at every step
    ret = decoded_source_return(states, reacher_reward, 2, gamma=0.9)
    # zero source actions: Reacher's control cost −|a|² is 0, only the distance counts
    assert ret.tolist() == pytest.approx([-0.3 * (1 + 0.9 + 0.81)] * 2)


def test_the_mask_drops_padding_steps():
    def x_gain(states, actions, next_states):  # reward = how far x moved
        return next_states[..., 0] - states[..., 0]

    decoded = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [9.0, 0.0]]])  # last step is padding
    mask = torch.tensor([[True, True, False]])
    assert decoded_source_return(decoded, x_gain, 1, 0.5, mask).item() == pytest.approx(1.0 + 0.5 * 2.0)
    assert decoded_source_return(decoded, x_gain, 1, 0.5).item() == pytest.approx(1.0 + 0.5 * 2.0 + 0.25 * 6.0)


def test_gradients_reach_the_decoded_states():
    states = torch.zeros(1, 3, 10, requires_grad=True)
    decoded_source_return(states + 0.1, reacher_reward, 2, 1.0).sum().backward()
    assert states.grad is not None and states.grad.abs().sum() > 0


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="source_action_dim"):
        decoded_source_return(torch.zeros(1, 3, 10), reacher_reward, 0, 1.0)
    with pytest.raises(ValueError, match="T\\+1 >= 2"):
        decoded_source_return(torch.zeros(1, 1, 10), reacher_reward, 2, 1.0)
    with pytest.raises(ValueError, match="source_reward must return"):
        decoded_source_return(torch.zeros(2, 3, 10), lambda s, a, n: s.sum(-1).sum(-1), 2, 1.0)
