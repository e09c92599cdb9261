"""The decoded source return: the one number CDPC ranks target trajectories by.

A target trajectory s_0..s_T is decoded into source states x_t = φ⁻¹(s)_t and scored by the
source reward:

    R(x) = Σ_{t<T} γ^t · m_t · r_src(x_t, 0, x_{t+1})

with zero source actions (there is no action correspondence, so the source reward's
control cost is left out and only its state terms rank trajectories) and an optional mask
m_t of the real steps of padded episodes. The same function ranks decoded trajectories in
L_pref (Eq. 2, `cdpc.decoder_training`), in the held-out preference accuracy (App. C.3,
`cdpc.evaluate`) and in the planner's score (`cdpc.imagination`): what the decoder is
trained to order is exactly what the planner maximises.
"""

from __future__ import annotations

from typing import Callable

import torch

Tensor = torch.Tensor
SourceReward = Callable[[Tensor, Tensor, Tensor], Tensor]
"""source_reward(states, actions, next_states) -> rewards: a source env's batched torch reward."""


def discounted_return(rewards: Tensor, gamma: float) -> Tensor:
    """Σ_t γ^t r_t over the last dimension: rewards [..., T] → [...]."""
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma}")
    discounts = gamma ** torch.arange(rewards.shape[-1], dtype=rewards.dtype, device=rewards.device)
    return (rewards * discounts).sum(-1)


def decoded_source_return(source_states: Tensor, source_reward: SourceReward, source_action_dim: int,
                          gamma: float, mask: Tensor | None = None) -> Tensor:
    """R of decoded source trajectories [..., T+1, d_src] → [...] (gradients flow to the states).

    mask [..., T]: 1 on real transitions, 0 on the padding after an episode's end.
    """
    if source_action_dim < 1:
        raise ValueError(f"source_action_dim must be >= 1, got {source_action_dim}")
    if source_states.ndim < 2 or source_states.shape[-2] < 2:
        raise ValueError(f"source_states must be [..., T+1 >= 2, d_src], got {tuple(source_states.shape)}")
    leading, steps = source_states.shape[:-2], source_states.shape[-2] - 1
    zero_actions = source_states.new_zeros(*leading, steps, source_action_dim)
    rewards = source_reward(source_states[..., :-1, :], zero_actions, source_states[..., 1:, :])
    if rewards.shape != (*leading, steps):
        raise ValueError(f"source_reward must return {list((*leading, steps))}, got {list(rewards.shape)}")
    if mask is not None:
        rewards = rewards * mask.to(rewards.dtype)
    return discounted_return(rewards, gamma)
