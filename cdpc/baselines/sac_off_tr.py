"""The true target reward of every D_tar transition, for the SAC-Off-TR baseline.

PRIVILEGED. SAC-Off-TR is a *-TR baseline: offline SAC (`cdpc.baselines.offline_sac`) on
D_tar with the **true** target reward, which CDPC and the other learners never see. It is
one of the few callers the reward firewall (`cdpc.data.firewall`) allows to read them;
a test in tests/test_data.py keeps the list of such modules short.
"""

from __future__ import annotations

import os

import numpy as np

from cdpc.data.firewall import read_true_rewards


def true_reward_transitions(path: str | os.PathLike, expected_metadata: dict | None = None) -> np.ndarray:
    """True reward of each transition [N] of the dataset at `path`, in the order of its
    `TargetDataset.transitions` (episodes in dataset order, steps in time order).

    PRIVILEGED: only the *-TR baselines and evaluation may call this (see the module docstring).
    """
    per_episode = read_true_rewards(path, expected_metadata)
    return np.concatenate(per_episode).astype(np.float64)
