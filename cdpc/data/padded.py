"""Every episode of a dataset as one padded tensor: the layout the LSTM decoder reads whole.

Decoder training (L_pref on labelled pairs) and the held-out preference accuracy both decode
whole episodes of D_tar; this is their shared view of it. It holds observations only.
"""

from __future__ import annotations

import numpy as np
import torch

from cdpc.data.arrays import EpisodeArrays


class PaddedEpisodes:
    """Every episode as one tensor [E, T_max + 1, d], padded by repeating the last state.

    The decoder is a causal LSTM, so padding after an episode's end never changes the
    decoding of its real steps; `mask` [E, T_max] marks the real transitions.
    """

    def __init__(self, dataset: EpisodeArrays):
        lengths = np.asarray(dataset.episode_lengths)
        t_max = int(lengths.max())
        # episode i's observations start at row episode_starts[i] + i of the flat layout;
        # steps past its end point at its last observation
        first = dataset.episode_starts + np.arange(dataset.n_episodes)
        rows = first[:, None] + np.minimum(np.arange(t_max + 1)[None, :], lengths[:, None])
        self.observations = torch.as_tensor(dataset.observations[rows], dtype=torch.float32)
        self.lengths = torch.as_tensor(lengths.copy())
        self.mask = torch.arange(t_max)[None, :] < self.lengths[:, None]

    def __len__(self) -> int:
        return len(self.lengths)
