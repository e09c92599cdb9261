"""BC-top-X%: behaviour cloning of the best X% of D_tar's episodes, ranked by the preferences.

The paper's BC baseline clones "the top X% trajectories" of D_tar. The learner has no returns
to rank them by (the reward firewall), so the ranking is the Bradley–Terry fit to the
preference labels (`cdpc.data.fit_bradley_terry`), and the policy is the planner's BC network
(`cdpc.models.BCPolicy`), its input statistics those of the cloned states.
"""

from __future__ import annotations

import numpy as np
import torch

from cdpc.data import TargetDataset, top_fraction
from cdpc.models import BCPolicy, Normalizer, train_bc


def clone_top_fraction(target: TargetDataset, ranking: np.ndarray, fraction: float, *, low, high, iterations: int,
                       batch_size: int, seed: int, progress: bool = True) -> tuple[BCPolicy, np.ndarray]:
    """BC on the transitions of the best `fraction` of episodes by `ranking` [n_episodes]; (policy, losses).

    The network is initialised from `seed` (torch's global stream, as every model here).
    """
    if not isinstance(target, TargetDataset):
        raise TypeError(f"target must be the learner's TargetDataset (the reward firewall), got "
                        f"{type(target).__name__}")
    ranking = np.asarray(ranking, dtype=np.float64)
    if ranking.shape != (target.n_episodes,):
        raise ValueError(f"ranking must score the {target.n_episodes} episodes of D_tar, got shape {ranking.shape}")
    steps = target.transitions
    rows = np.isin(steps.episode_index, top_fraction(ranking, fraction))
    torch.manual_seed(seed)
    policy = BCPolicy(target.observations.shape[1], target.actions.shape[1], low=low, high=high,
                      state_normalizer=Normalizer.from_data(steps.states[rows]))
    losses = train_bc(policy, steps.states[rows], steps.actions[rows], iterations=iterations, batch_size=batch_size,
                      seed=seed, progress=progress)
    return policy, losses
