"""A reward model fitted to preference labels alone: the reward of the SAC-Off-RM baseline.

r_psi(s, a, s') is an MLP (256x256, ReLU) on the normalised transition. It is fitted to the
labelled pairs of target trajectories by the Bradley–Terry model over *summed* predicted
rewards (the usual preference-based RL objective):

    P(tau_first > tau_second) = sigmoid(R_psi(tau_first) - R_psi(tau_second)),
    R_psi(tau) = sum over the transitions of tau of r_psi(s, a, s'),

minimising the cross-entropy to the label y (1: first preferred, 0: second, 0.5: equal,
i.e. a soft target of 1/2, which pulls the two summed rewards together).

Reward firewall: this module learns from a `TargetDataset` and `PreferenceLabels` only;
it refuses any other dataset type, and it never reads true rewards.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from cdpc.data.arrays import Transitions
from cdpc.data.firewall import TargetDataset
from cdpc.data.preferences import PreferenceLabels
from cdpc.losses import preference_loss
from cdpc.models.fit import minimise
from cdpc.models.normalizer import Checkpointed, Normalizer, as_tensor, check_last_dim


def transition_features(states, actions, next_states) -> np.ndarray:
    """The model's input: (s, a, s') side by side, [N, 2d + a]."""
    return np.concatenate([np.asarray(states), np.asarray(actions), np.asarray(next_states)], axis=-1)


class RewardModel(Checkpointed):
    """features (s, a, s') [..., 2d + a] → predicted reward [...]."""

    def __init__(self, state_dim: int, action_dim: int, hidden: tuple[int, ...] | list[int] = (256, 256),
                 input_normalizer: Normalizer | None = None):
        super().__init__()
        self.state_dim, self.action_dim = int(state_dim), int(action_dim)
        self.hidden = tuple(int(width) for width in hidden)
        if self.state_dim < 1 or self.action_dim < 1 or not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"dims and hidden widths must be positive, got {state_dim}, {action_dim}, {hidden}")
        self.input_dim = 2 * self.state_dim + self.action_dim
        self.input_normalizer = input_normalizer or Normalizer(self.input_dim)
        if self.input_normalizer.dim != self.input_dim:
            raise ValueError(f"input_normalizer must have dim {self.input_dim}, got {self.input_normalizer.dim}")
        widths = [self.input_dim, *self.hidden]
        layers: list[nn.Module] = []
        for width_in, width_out in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(width_in, width_out), nn.ReLU()]
        self.net = nn.Sequential(*layers, nn.Linear(widths[-1], 1))

    def config(self) -> dict:
        # The normaliser's statistics are buffers, restored with the weights.
        return {"state_dim": self.state_dim, "action_dim": self.action_dim, "hidden": list(self.hidden)}

    def forward(self, features) -> torch.Tensor:
        features = as_tensor(features, self.device)
        check_last_dim("features", features, self.input_dim)
        return self.net(self.input_normalizer.normalize(features)).squeeze(-1)


def padded_episode_rows(starts: torch.Tensor, lengths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Transition rows [B, T_max] of B episodes given their first rows and lengths [B], and
    the mask [B, T_max] of the real ones.

    Episodes differ in length (terminations, the cut last episode); the padding points at
    row 0 and is masked out of the sums.
    """
    offsets = torch.arange(int(lengths.max()))
    mask = offsets[None, :] < lengths[:, None]
    rows = torch.where(mask, starts[:, None] + offsets[None, :], torch.zeros((), dtype=torch.long))
    return rows, mask


def train_reward_model(dataset: TargetDataset, labels: PreferenceLabels, *, iterations: int, batch_pairs: int = 32,
                       lr: float = 3e-4, seed: int, progress: bool = True,
                       hidden: tuple[int, ...] = (256, 256), device: str | torch.device = "cpu"
                       ) -> tuple[RewardModel, np.ndarray]:
    """Fit a RewardModel to the training pairs of `labels`; returns it and each iteration's loss.

    Only the training pairs are used (`labels.train()`): held-out pairs measure the model.
    Each iteration draws `batch_pairs` pairs uniformly (a seeded generator) and takes one
    Adam step on the Bradley–Terry loss. The initial weights are drawn from `seed` too,
    without touching torch's global RNG, so the result is deterministic for a seed on CPU.
    """
    if not isinstance(dataset, TargetDataset):
        raise TypeError(f"train_reward_model learns from a TargetDataset (the reward-free view of D_tar, "
                        f"cdpc.data.load_learner_dataset), got {type(dataset).__name__}")
    if not isinstance(labels, PreferenceLabels):
        raise TypeError(f"labels must be PreferenceLabels, got {type(labels).__name__}")
    if iterations < 1 or batch_pairs < 1:
        raise ValueError(f"iterations and batch_pairs must be positive, got {iterations} and {batch_pairs}")
    if labels.n_trajectories != dataset.n_episodes:
        raise ValueError(f"labels are for {labels.n_trajectories} trajectories, the dataset has {dataset.n_episodes}")
    labels = labels.train()
    if len(labels) == 0:
        raise ValueError("no training pairs among the labels")

    steps = dataset.transitions
    features = transition_features(steps.states, steps.actions, steps.next_states)
    with torch.random.fork_rng(devices=[]):  # seeded initial weights; the caller's RNG stream is left alone
        torch.manual_seed(seed)
        model = RewardModel(dataset.observations.shape[1], dataset.actions.shape[1], hidden=hidden,
                            input_normalizer=Normalizer.from_data(features))
    model = model.to(device)
    features = as_tensor(features, model.device)
    # np.array copies: the labels' and dataset's arrays are read-only, torch wants its own.
    first, second = torch.as_tensor(np.array(labels.first)), torch.as_tensor(np.array(labels.second))
    targets = torch.as_tensor(np.array(labels.label), dtype=torch.float32)
    episode_starts = torch.as_tensor(np.array(dataset.episode_starts))
    episode_lengths = torch.as_tensor(np.array(dataset.episode_lengths))

    generator = torch.Generator().manual_seed(seed)  # CPU indices: the same stream on every device
    def batch_loss(_step: int) -> torch.Tensor:
        pairs = torch.randint(len(targets), (batch_pairs,), generator=generator)
        # Both episodes of every pair in one forward pass: [2B, T_max] rows, masked sums.
        episodes = torch.cat([first[pairs], second[pairs]])
        rows, mask = padded_episode_rows(episode_starts[episodes], episode_lengths[episodes])
        rows, mask = rows.to(model.device), mask.to(model.device)
        episode_returns = (model(features[rows]) * mask).sum(dim=1)
        return preference_loss(episode_returns[:batch_pairs], episode_returns[batch_pairs:],
                               targets[pairs].to(model.device))

    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    return model, minimise(model, optimizer, iterations, batch_loss, desc="reward model", progress=progress)


@torch.no_grad()
def predicted_rewards(model: RewardModel, transitions: Transitions, *, batch_size: int = 65536) -> np.ndarray:
    """The model's reward of every transition [N] (float64), computed in batches."""
    features = transition_features(transitions.states, transitions.actions, transitions.next_states)
    out = np.empty(len(features), dtype=np.float64)
    for begin in range(0, len(features), batch_size):
        out[begin:begin + batch_size] = model(features[begin:begin + batch_size]).cpu().numpy()
    return out
