"""Source-domain datasets: the same collection, rewards included.

The source MDP is fully accessible (cheap simulator, known reward), so its data carries
rewards and behaviour labels, for the models that need them (learned source dynamics,
DCC's forward model). Collect with `collect_episodes(source_env_id, pi_src, ...)`, store
with `write_dataset(path, episodes, env_id=source_env_id, metadata=...)`, read with
`load_source_dataset(path)`.

Never point `load_source_dataset` at a TARGET dataset: target data is read by learners
only through `cdpc.data.firewall.load_learner_dataset`. To make that mistake loud, a
source dataset's metadata must say `"domain": "source"` (see `load_source_dataset`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from cdpc.data.arrays import EpisodeArrays, _read_only, flat_layout
from cdpc.data.store import DatasetMismatchError, SIDECAR, read_episode_fields, user_metadata

SOURCE_FIELDS = ("observations", "actions", "rewards", "terminations", "truncations", "behaviour")


@dataclass(frozen=True, eq=False)
class SourceDataset(EpisodeArrays):
    """Source-domain episodes with rewards [N] and behaviour labels [E] ('expert'/'random')."""

    rewards: np.ndarray = None
    behaviour: np.ndarray = None

    def __post_init__(self):
        super().__post_init__()
        if self.rewards is None or len(self.rewards) != self.n_transitions:
            raise ValueError(f"rewards must have {self.n_transitions} rows")
        object.__setattr__(self, "rewards", _read_only(np.asarray(self.rewards, dtype=np.float64)))
        object.__setattr__(self, "behaviour", _read_only(np.asarray(self.behaviour)))

    @cached_property
    def returns(self) -> np.ndarray:
        """Undiscounted return of each episode [E]."""
        return _read_only(np.add.reduceat(self.rewards, self.episode_starts))


def load_source_dataset(path: str | os.PathLike, expected_metadata: dict | None = None) -> SourceDataset:
    """Load a source-domain dataset with its rewards.

    Refuses (DatasetMismatchError) a dataset whose metadata lacks `"domain": "source"`, so
    that target data cannot slip past the reward firewall through this door.
    """
    record, fields = read_episode_fields(path, SOURCE_FIELDS, expected_metadata)
    if record.get("domain") != "source":
        raise DatasetMismatchError(
            f"{os.fspath(path)}/{SIDECAR} has domain={record.get('domain')!r}, expected 'source': "
            "load target data with cdpc.data.firewall.load_learner_dataset")
    return SourceDataset(
        env_id=record["env_id"],
        **flat_layout(fields),
        metadata=user_metadata(record),
        rewards=np.concatenate(fields["rewards"]),
        behaviour=np.array([str(b) for b in fields["behaviour"]]),
    )
