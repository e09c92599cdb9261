"""A read-only, flat layout of a dataset's episodes, shared by the target and source views.

Episodes are concatenated: `actions`, `terminations`, `truncations` hold every transition
in episode order ([N, ...], N = total transitions); `observations` holds each episode's
T+1 observations in the same order ([N + E, d], E = episodes). `episode_lengths` [E] gives
the boundaries. Per-episode slices and a flat (s, a, s') view are derived from these.
Every array is made read-only so that no learner can alter data another one shares.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np


class EpisodeSteps(NamedTuple):
    """One episode: observations [T+1, d], actions [T, a], terminations [T], truncations [T]."""

    observations: np.ndarray
    actions: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray


class Transitions(NamedTuple):
    """Flat (s, a, s') transitions of all episodes, [N, ...] each."""

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    episode_index: np.ndarray


def _read_only(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class EpisodeArrays:
    """Episodes of one env in the flat layout described in the module docstring."""

    env_id: str
    observations: np.ndarray
    actions: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    episode_lengths: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        lengths = np.asarray(self.episode_lengths, dtype=np.int64)
        n, e = int(lengths.sum()), len(lengths)
        if (lengths < 1).any():
            raise ValueError("every episode must have at least one transition")
        expected = {"observations": n + e, "actions": n, "terminations": n, "truncations": n}
        for name, rows in expected.items():
            if len(getattr(self, name)) != rows:
                raise ValueError(f"{name} must have {rows} rows for {e} episodes of {n} transitions, "
                                 f"got {len(getattr(self, name))}")
        for name in ("observations", "actions", "terminations", "truncations"):
            object.__setattr__(self, name, _read_only(getattr(self, name)))
        object.__setattr__(self, "episode_lengths", _read_only(lengths))

    @property
    def n_episodes(self) -> int:
        return len(self.episode_lengths)

    @property
    def n_transitions(self) -> int:
        return len(self.actions)

    @cached_property
    def episode_starts(self) -> np.ndarray:
        """Index of each episode's first transition in the flat transition arrays."""
        starts = np.concatenate([[0], np.cumsum(self.episode_lengths)[:-1]]).astype(np.int64)
        return _read_only(starts)

    def episode(self, index: int) -> EpisodeSteps:
        """Episode `index` as views of the flat arrays."""
        if not -self.n_episodes <= index < self.n_episodes:
            raise IndexError(f"episode {index} out of range for {self.n_episodes} episodes")
        index %= self.n_episodes
        start, length = int(self.episode_starts[index]), int(self.episode_lengths[index])
        obs_start = start + index  # each earlier episode contributes one extra observation
        return EpisodeSteps(
            observations=self.observations[obs_start : obs_start + length + 1],
            actions=self.actions[start : start + length],
            terminations=self.terminations[start : start + length],
            truncations=self.truncations[start : start + length],
        )

    def episodes(self):
        """Iterate over all episodes in order."""
        return (self.episode(i) for i in range(self.n_episodes))

    @cached_property
    def transitions(self) -> Transitions:
        """All (s, a, s') transitions, e.g. for dynamics models and L_dcc batches."""
        episode_index = np.repeat(np.arange(self.n_episodes), self.episode_lengths)
        state_rows = np.arange(self.n_transitions) + episode_index
        return Transitions(
            states=_read_only(self.observations[state_rows]),
            actions=self.actions,
            next_states=_read_only(self.observations[state_rows + 1]),
            terminations=self.terminations,
            truncations=self.truncations,
            episode_index=_read_only(episode_index),
        )


def flat_layout(fields: dict[str, list[np.ndarray]]) -> dict[str, np.ndarray]:
    """The EpisodeArrays fields from per-episode arrays (as `store.read_episode_fields` gives)."""
    return {
        "observations": np.concatenate(fields["observations"]),
        "actions": np.concatenate(fields["actions"]),
        "terminations": np.concatenate(fields["terminations"]).astype(bool),
        "truncations": np.concatenate(fields["truncations"]).astype(bool),
        "episode_lengths": np.array([len(a) for a in fields["actions"]], dtype=np.int64),
    }
