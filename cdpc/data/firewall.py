"""The reward firewall: what learners may see of the target dataset D_tar, and what they may not.

The paper's learner never observes the target reward; it gets trajectories and preference
labels. The true rewards are on disk (the teacher needs them, and so does evaluation), so
this module draws the line in code:

* `load_learner_dataset(path)` -> `TargetDataset`: the ONE loader for every learner
  (CDPC's decoder, BC, dynamics models, reward models, DCC, CMD, BC-top-X, SAC-Off-RM).
  It holds observations, actions, terminations, truncations and episode boundaries, and
  nothing else: no reward in any form, and no handle on the Minari dataset or the file
  through which one could reach the rewards.
* `read_true_rewards(path)`, `true_returns(path)`: the ONE accessor of true target rewards.

**Behaviour labels are withheld from learners too.** Which trajectories the expert made is
nearly as informative as the returns (the expert's are the good ones), so a learner that
knew it could pick "the best X%" without any preference label. The labels are stored (as
Minari per-episode metadata) and read only through `read_behaviour`, which is on the same
side of the firewall as the rewards. The dataset's aggregate expert share (a param) stays in
the metadata. Reset seeds are not withheld (they carry no information about quality) but
the view does not need them either.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from cdpc.data.arrays import EpisodeArrays, flat_layout
from cdpc.data.store import read_episode_fields, user_metadata

LEARNER_FIELDS = ("observations", "actions", "terminations", "truncations")


@dataclass(frozen=True, eq=False)
class TargetDataset(EpisodeArrays):
    """The learner's view of D_tar: trajectories without rewards or behaviour labels.

    Fields (see `cdpc.data.arrays`): env_id, observations [N+E, d], actions [N, a],
    terminations [N], truncations [N], episode_lengths [E], metadata (the params that made
    the data); derived: episode_starts, episode(i), episodes(), transitions (s, a, s').
    """


def load_learner_dataset(path: str | os.PathLike, expected_metadata: dict | None = None) -> TargetDataset:
    """Load the reward-free view of the target dataset at `path`.

    expected_metadata: if given, checked first (DatasetMismatchError on other params).
    Raises DatasetCorruptError on a truncated, altered or incomplete dataset.
    """
    record, fields = read_episode_fields(path, LEARNER_FIELDS, expected_metadata)
    return TargetDataset(
        env_id=record["env_id"],
        **flat_layout(fields),
        metadata=user_metadata(record),
    )


# ---------------------------------------------------------------- the privileged side


def read_true_rewards(path: str | os.PathLike, expected_metadata: dict | None = None) -> list[np.ndarray]:
    """True per-step target rewards, one array [T_i] per episode, in dataset order.

    PRIVILEGED. The only callers allowed: the preference teacher (`cdpc.data.preferences`
    via `true_returns`), the *-TR baselines (SAC-Off-TR, CAT-TR), and evaluation (measuring
    returns, never feeding them to a learner). No reward-free learner may call this; a test
    checks that what such a learner computes does not change when these rewards do.
    """
    _, fields = read_episode_fields(path, ("rewards",), expected_metadata)
    return [np.asarray(r, dtype=np.float64) for r in fields["rewards"]]


def true_returns(path: str | os.PathLike, expected_metadata: dict | None = None) -> np.ndarray:
    """True undiscounted target return of each episode [E]. PRIVILEGED: see read_true_rewards."""
    return np.array([r.sum() for r in read_true_rewards(path, expected_metadata)], dtype=np.float64)


def read_behaviour(path: str | os.PathLike, expected_metadata: dict | None = None) -> np.ndarray:
    """Who made each episode, 'expert' or 'random' [E]. PRIVILEGED like the rewards.

    Allowed callers: evaluation and analysis (e.g. returns of the expert part, Fig. 9).
    """
    _, fields = read_episode_fields(path, ("behaviour",), expected_metadata)
    return np.array([str(b) for b in fields["behaviour"]])
