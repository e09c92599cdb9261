"""True returns of a policy in a real env: one episode after another, or all of them in lockstep.

Why lockstep: a method is evaluated on 20+ independent episodes, and the cross-domain planner's
control step is hundreds of small tensor operations (cdpc.mpc). Advancing every episode together
turns E steps of m candidates into one step of E·m candidates, which fills the cores that one
episode's step cannot (README "Speed").

A `LockstepPolicy` acts for a batch of episodes at once: `reset(seeds)` starts episode i of the
batch with seeds[i], and `act(observations, episodes)` maps the observations [k, d] of the k
episodes still running (their indices into seeds) to actions [k, a]. A policy that keeps a random
stream keeps one per episode, drawn in the episode's own order: an episode's actions do not depend
on which others run beside it, to float tolerance: batched products may sum in another order
(tests/test_lockstep.py; the paper's planner takes bit-identical actions, README "Speed").
`Stateless` makes one of a function that
maps a batch of observations to a batch of actions (BC, a SAC expert's mean action).

Any other policy is a plain callable obs [d] -> action [a], with an optional `reset(seed)`
before each episode: its episodes run one after another.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from tqdm import tqdm  # plain text bar: readable in logs and in papermill's captured stderr


def as_seeds(seeds: int | Sequence[int]) -> list[int]:
    """One seed (a single episode) or one per episode, as a list."""
    return [int(seeds)] if isinstance(seeds, (int, np.integer)) else [int(seed) for seed in seeds]


class LockstepPolicy:
    """A policy for a batch of episodes advanced together (see the module docstring)."""

    def reset(self, seeds: int | Sequence[int]) -> None:
        """Start a batch of len(seeds) episodes (one, for an int), episode i's randomness seeded with seeds[i]."""

    def act(self, observations: np.ndarray, episodes: np.ndarray) -> np.ndarray:
        """Actions [k, a] for the observations [k, d] of the running episodes `episodes` [k]."""
        raise NotImplementedError

    def __call__(self, observation) -> np.ndarray:
        """One observation [d] of a single episode (reset with one seed) -> its action [a]."""
        return self.act(np.asarray(observation)[None], np.zeros(1, dtype=np.int64))[0]


class Stateless(LockstepPolicy):
    """A deterministic, memoryless policy given as `actions_of`: observations [k, d] -> actions
    [k, a], and one observation [d] -> its action [a] (as SB3's `predict` and BC's `act` do)."""

    def __init__(self, actions_of: Callable[[np.ndarray], np.ndarray]):
        self.actions_of = actions_of

    def act(self, observations: np.ndarray, episodes: np.ndarray) -> np.ndarray:
        return np.asarray(self.actions_of(observations))

    def __call__(self, observation) -> np.ndarray:
        return np.asarray(self.actions_of(observation))


def episode_returns(policy, make_env: Callable[[], object], seeds: Sequence[int], *,
                    progress: str | None = None) -> np.ndarray:
    """Undiscounted true returns [len(seeds)] of `policy`, episode i reset with seeds[i].

    make_env() builds one env (a lockstep policy gets one per episode; any other policy one for
    all). progress: a bar's label (None: no bar).
    Reads the true reward: it measures, it does not learn (the reward firewall, DESIGN.md).
    """
    seeds = as_seeds(seeds)
    if not seeds:
        raise ValueError("episodes must be positive, got 0 seeds")
    if isinstance(policy, LockstepPolicy):
        return _lockstep_returns(policy, make_env, seeds, progress)
    env = make_env()
    try:
        return sequential_returns(policy, env, seeds, progress)
    finally:
        env.close()


def sequential_returns(policy: Callable, env, seeds: Sequence[int], progress: str | None = None) -> np.ndarray:
    """Returns [len(seeds)] of a plain policy in `env`, one episode after another (the env stays open)."""
    returns = np.zeros(len(seeds), dtype=np.float64)
    for i in tqdm(range(len(seeds)), desc=progress, disable=progress is None, leave=False):
        obs, _ = env.reset(seed=seeds[i])
        if hasattr(policy, "reset"):  # a stateful policy (e.g. an LSTM's history) starts each episode afresh
            policy.reset(seeds[i])
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            returns[i] += float(reward)
            done = terminated or truncated
    return returns


def _lockstep_returns(policy: LockstepPolicy, make_env: Callable[[], object], seeds: list[int],
                      progress: str | None) -> np.ndarray:
    envs = [make_env() for _ in seeds]
    try:
        observations = [env.reset(seed=seed)[0] for env, seed in zip(envs, seeds)]
        policy.reset(seeds)
        returns = np.zeros(len(seeds), dtype=np.float64)
        running = list(range(len(seeds)))
        with tqdm(desc=progress, disable=progress is None, leave=False, unit="step") as bar:
            while running:
                actions = policy.act(np.stack([observations[i] for i in running]), np.asarray(running))
                still_running = []
                for i, action in zip(running, actions):
                    observations[i], reward, terminated, truncated, _ = envs[i].step(action)
                    returns[i] += float(reward)
                    if not (terminated or truncated):
                        still_running.append(i)
                running = still_running
                bar.update(1)
        return returns
    finally:
        for env in envs:
            env.close()
