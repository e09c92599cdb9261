"""Collect episodes from a mixture of an expert policy and a uniform random policy.

This is how the target dataset D_tar of the paper is made (D4RL style): a share
`expert_ratio` (the paper's alpha, default 0.2, Fig. 9 varies it, 0 included) of the
episodes comes from the target expert, the rest from uniform random actions. The same
function collects the source-domain data, whose rewards are freely usable.

Two choices worth knowing:

* **Every episode starts from its own initial state**: episode k is reset with
  `reset(seed=reset_seed_base + k)`. The authors' code reset every episode with one seed,
  so all trajectories shared one initial state; this project does not repeat that.
* **Who acts in an episode is drawn per episode** (a Bernoulli(expert_ratio) draw from a
  seeded generator), not "exactly round(ratio * n)". The number of episodes is not known in
  advance (it depends on terminations), and a fixed pattern (say every fifth episode) would
  let a learner recover the behaviour from an episode's position. The realised share is
  returned with the episodes (`expert_share`) and recorded in the dataset's metadata.
  `expert_ratio` is a share of *episodes*; in envs that terminate early (Walker2d) the share
  of *transitions* differs, and both are recorded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
from tqdm import tqdm  # text bar: readable in logs and papermill output

from cdpc.envs import make_env

Policy = Callable[[np.ndarray], np.ndarray]
Behaviour = Literal["expert", "random"]


@dataclass(frozen=True, eq=False)
class Episode:
    """One collected episode, rewards included (the dataset writer decides who sees them).

    observations [T+1, d] (the last one is the state after the last action), actions [T, a],
    rewards [T], terminations [T], truncations [T] (bool; the final step of an episode cut
    short by the time limit or by the transition budget is a truncation), behaviour: who
    acted, seed: the seed its initial state was reset with.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    behaviour: Behaviour
    seed: int

    def __post_init__(self):
        steps = len(self.actions)
        if self.observations.shape[0] != steps + 1:
            raise ValueError(
                f"an episode of {steps} actions needs {steps + 1} observations, got {self.observations.shape[0]}"
            )
        for name in ("rewards", "terminations", "truncations"):
            if getattr(self, name).shape != (steps,):
                raise ValueError(f"{name} must have shape ({steps},), got {getattr(self, name).shape}")
        if self.behaviour not in ("expert", "random"):
            raise ValueError(f"behaviour must be 'expert' or 'random', got {self.behaviour!r}")

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def total_reward(self) -> float:
        return float(self.rewards.sum())


def default_reset_seed_base(seed: int) -> int:
    """A reset-seed base derived from `seed`, far from small integers.

    Evaluation code tends to reset with seeds 0, 1, 2, ...; deriving the dataset's reset
    seeds through a hash keeps its initial states apart from those (and from another
    dataset's made with a neighbouring seed).
    """
    return int(np.random.SeedSequence([seed, 0xDA7A]).generate_state(1)[0] % (2**31 - 2**20))


def collection_params(transitions: int, expert_ratio: float, seed: int, max_episode_steps: int = 0) -> dict:
    """What made a dataset, for its metadata (an episode cap only when there is one)."""
    params = {"transitions": transitions, "expert_ratio": expert_ratio, "seed": seed}
    return {**params, "max_episode_steps": max_episode_steps} if max_episode_steps else params


def collect_episodes(
    env_id: str,
    policy: Policy | None,
    *,
    transitions: int,
    expert_ratio: float,
    seed: int,
    reset_seed_base: int | None = None,
    progress: bool = True,
    env_kwargs: dict | None = None,
    max_episode_steps: int = 0,
) -> list[Episode]:
    """Collect exactly `transitions` transitions in `env_id`; deterministic for a seed.

    policy: the expert, `policy(obs) -> action` (None: no expert, then expert_ratio must be 0).
    Random episodes sample `env.action_space` with its own generator seeded from `seed`.
    The last episode is cut when the budget is reached and its final step marked truncated.
    Episode k is reset with seed `reset_seed_base + k` (default: derived from `seed`).
    max_episode_steps > 0 caps every episode (a smoke-scale shortcut for 1000-step envs).
    """
    if not isinstance(transitions, (int, np.integer)) or transitions < 1:
        raise ValueError(f"transitions must be a positive integer, got {transitions!r}")
    if not 0.0 <= expert_ratio <= 1.0:
        raise ValueError(f"expert_ratio must be in [0, 1], got {expert_ratio}")
    if policy is None and expert_ratio > 0:
        raise ValueError(f"expert_ratio={expert_ratio} needs an expert policy, got policy=None")
    if reset_seed_base is None:
        reset_seed_base = default_reset_seed_base(seed)

    # Independent streams: who acts, and the random policy's actions. Changing the ratio
    # does not change the random actions a given random episode would take.
    behaviour_stream, action_stream = np.random.SeedSequence(seed).spawn(2)
    behaviour_rng = np.random.default_rng(behaviour_stream)
    if max_episode_steps:
        env_kwargs = {**(env_kwargs or {}), "max_episode_steps": max_episode_steps}
    env = make_env(env_id, **(env_kwargs or {}))
    env.action_space.seed(int(action_stream.generate_state(1)[0]))

    episodes: list[Episode] = []
    collected = 0
    bar = tqdm(total=int(transitions), desc=f"collect {env_id}", unit="step", disable=not progress)
    try:
        while collected < transitions:
            behaviour: Behaviour = "expert" if behaviour_rng.random() < expert_ratio else "random"
            act = policy if behaviour == "expert" else (lambda _obs: env.action_space.sample())
            episode_seed = reset_seed_base + len(episodes)
            episode = _run_episode(env, act, episode_seed, behaviour, budget=transitions - collected)
            episodes.append(episode)
            collected += episode.length
            bar.update(episode.length)
    finally:
        bar.close()
        env.close()
    return episodes


def expert_share(episodes: list[Episode]) -> dict[str, float]:
    """The realised expert share, of episodes and of transitions."""
    expert = [e for e in episodes if e.behaviour == "expert"]
    return {
        "episodes": len(expert) / len(episodes),
        "transitions": sum(e.length for e in expert) / sum(e.length for e in episodes),
    }


def _run_episode(env, act: Policy, seed: int, behaviour: Behaviour, *, budget: int) -> Episode:
    """Run one episode of at most `budget` steps from reset(seed=seed)."""
    obs, _ = env.reset(seed=int(seed))
    observations = [np.asarray(obs)]
    actions, rewards, terminations, truncations = [], [], [], []
    while True:
        action = np.asarray(act(observations[-1]), dtype=env.action_space.dtype)
        if action.shape != env.action_space.shape:
            raise ValueError(f"policy returned an action of shape {action.shape}, expected {env.action_space.shape}")
        obs, reward, terminated, truncated, _ = env.step(action)
        observations.append(np.asarray(obs))
        actions.append(action)
        rewards.append(float(reward))
        out_of_budget = len(actions) >= budget
        terminations.append(bool(terminated))
        # A step that both terminates and exhausts the budget is a termination only.
        truncations.append(bool(truncated) or (out_of_budget and not terminated))
        if terminated or truncated or out_of_budget:
            break
    return Episode(
        observations=np.stack(observations),
        actions=np.stack(actions),
        rewards=np.asarray(rewards, dtype=np.float64),
        terminations=np.asarray(terminations, dtype=bool),
        truncations=np.asarray(truncations, dtype=bool),
        behaviour=behaviour,
        seed=int(seed),
    )
