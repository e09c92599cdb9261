"""Measuring methods: true target returns on fresh initial states, preference accuracy, decoder curves.

This module is on the privileged side of the reward firewall: it runs policies in the
target env and reads the env's true reward, to *measure*. Nothing it computes is fed to a
learner. Its reference policies:

- `zero_policy`: the zero action. On Reacher it is the honest floor: uniform random
  actions lose about −61 a 50-step episode, mostly control cost, so a score normalised by
  them flatters every method.
- `random_policy`: uniform random actions from a seeded generator.

Seeds. Evaluation episode i resets the env with seed `EVALUATION_SEED + i`, the same for
every method and every learning seed, so methods are compared on identical initial states
(and a comparison can be paired by them). The decoder curve (Fig. 6) uses other
episodes, `VALIDATION_SEED + i`: choices made by looking at the curve never see the
evaluation's initial states. Both are far from D_tar's reset seeds, which are hashed from
the data seed (`cdpc.data.collect.default_reset_seed_base`).
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np
import pandas as pd
import torch

from cdpc.data import PaddedEpisodes, PreferenceLabels
from cdpc.experts import evaluate_returns
from cdpc.returns import decoded_source_return
from cdpc.rollouts import LockstepPolicy, Stateless, as_seeds

EVALUATION_SEED = 0
VALIDATION_SEED = 500_000


def zero_policy(action_dim: int) -> Stateless:
    return Stateless(lambda observations: np.zeros((*np.shape(observations)[:-1], action_dim), dtype=np.float32))


class RandomPolicy(LockstepPolicy):
    """Uniform actions in [low, high]; one stream per episode, seeded by its reset seed."""

    def __init__(self, low, high):
        self.low, self.high = np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32)
        self.reset(0)

    def reset(self, seeds) -> None:
        self.rngs = [np.random.default_rng([seed, 0x7A4D]) for seed in as_seeds(seeds)]

    def act(self, observations: np.ndarray, episodes: np.ndarray) -> np.ndarray:
        return np.stack([self.rngs[e].uniform(self.low, self.high).astype(np.float32) for e in episodes])


def episode_returns(policy: Callable, env_id: str, episodes: int, *, validation: bool = False,
                    max_episode_steps: int = 0, label: str | None = None) -> np.ndarray:
    """True undiscounted target returns [episodes] of `policy` on the evaluation (or validation) episodes.

    max_episode_steps > 0 caps each episode (a smoke-scale shortcut; 0 keeps the env's own).
    """
    env_kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    base = VALIDATION_SEED if validation else EVALUATION_SEED
    return evaluate_returns(policy, env_id, episodes, base, env_kwargs=env_kwargs, progress=label)


@torch.no_grad()
def preference_accuracy(decoder, episodes: PaddedEpisodes, labels: PreferenceLabels, source_reward: Callable,
                        source_action_dim: int, gamma: float) -> float:
    """App. C.3: share of strictly labelled pairs whose decoded source returns keep the label's order.

    labels: the held-out pairs (`PreferenceLabels.heldout_pairs()`); equal labels are skipped.
    """
    strict = labels.label != 0.5
    if not strict.any():
        raise ValueError("no strictly labelled pairs to measure preference accuracy on")
    first, second = (torch.as_tensor(x[strict]) for x in (labels.first, labels.second))
    decoder.eval()
    returns = []
    for rows in (first, second):
        decoded = decoder(episodes.observations[rows])
        returns.append(decoded_source_return(decoded, source_reward, source_action_dim, gamma, episodes.mask[rows]))
    predicted_first = (returns[0] > returns[1]).numpy()
    return float((predicted_first == (labels.label[strict] == 1)).mean())


def checkpoint_curve(method: str, checkpoints: Iterable[tuple[int, object]], validation_return: Callable,
                     accuracy: Callable | None = None) -> pd.DataFrame:
    """Fig. 6's curve of one method: the validation return (and preference accuracy) per checkpoint.

    checkpoints: (iteration, decoder) pairs; validation_return(decoder) -> mean return on the
    validation episodes (e.g. the planner with that decoder); accuracy(decoder) -> held-out
    preference accuracy, for methods whose checkpoints are state decoders.
    Rows: method, iteration, return_mean[, preference_accuracy].
    """
    rows = []
    for iteration, decoder in checkpoints:
        row = {"method": method, "iteration": int(iteration), "return_mean": float(validation_return(decoder))}
        if accuracy is not None:
            row["preference_accuracy"] = float(accuracy(decoder))
        rows.append(row)
    if not rows:
        raise ValueError(f"no checkpoints of {method!r} to draw a curve from")
    return pd.DataFrame(rows)


def normalized_score(value, random_return: float, expert_return: float):
    """(R − R_random) / (R_expert − R_random): 0 at the random policy, 1 at the target expert."""
    if expert_return == random_return:
        raise ValueError("expert and random returns are equal: the normalised score is undefined")
    return (np.asarray(value, dtype=np.float64) - random_return) / (expert_return - random_return)
