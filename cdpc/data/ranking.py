"""Rank trajectories from preference labels alone, for "the best X%" (BC-top-X, filtering).

The authors' code picked the top trajectories by TRUE target return, a leak of the hidden
reward. Here the ranking is fitted to the labels only: these functions take a
`PreferenceLabels` and a trajectory count, never returns or rewards (a test checks the
signatures).

* `fit_bradley_terry`: maximum a posteriori Bradley-Terry scores s, with
  P(i > j) = sigmoid(s_i - s_j), "equal" labels as a half-half soft target, and a Gaussian
  prior (l2/2)·Σ s² that keeps the scores finite when the labels are separable and puts
  never-compared trajectories at 0 (average). The objective is strictly convex, so the
  optimum is unique; full-batch L-BFGS in float64 from s = 0 reaches it deterministically,
  no seed involved.
* `win_rate_scores`: a smoothed win rate, simpler and assumption-light.
* `top_fraction`: the indices of the best `fraction` of trajectories by score.
"""

from __future__ import annotations

import numpy as np
import torch

from cdpc.data.preferences import PreferenceLabels


def fit_bradley_terry(labels: PreferenceLabels, n_trajectories: int, *, l2: float = 1e-2,
                      steps: int = 200) -> np.ndarray:
    """Bradley-Terry scores [n_trajectories] fitted to `labels` (use `labels.train()`)."""
    if not l2 > 0:
        raise ValueError(f"l2 must be > 0 (it keeps separable labels' scores finite), got {l2}")
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    _check_indices(labels, n_trajectories)
    first = torch.tensor(labels.first, dtype=torch.int64)
    second = torch.tensor(labels.second, dtype=torch.int64)
    target = torch.tensor(labels.label, dtype=torch.float64)
    scores = torch.zeros(n_trajectories, dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.LBFGS([scores], lr=1.0, max_iter=steps, tolerance_grad=1e-10,
                                  tolerance_change=1e-14, history_size=20, line_search_fn="strong_wolfe")

    def objective():
        optimiser.zero_grad()
        margin = scores[first] - scores[second]
        loss = torch.nn.functional.binary_cross_entropy_with_logits(margin, target, reduction="sum")
        loss = loss + 0.5 * l2 * (scores**2).sum()
        loss.backward()
        return loss

    optimiser.step(objective)
    return scores.detach().numpy().copy()


def win_rate_scores(labels: PreferenceLabels, n_trajectories: int, *, prior_games: float = 1.0) -> np.ndarray:
    """Smoothed win rate [n_trajectories]: (wins + ½·ties + ½·prior) / (games + prior).

    `prior_games` imaginary drawn games pull rarely compared trajectories toward 0.5 (the
    score of a trajectory never compared).
    """
    if not prior_games > 0:
        raise ValueError(f"prior_games must be > 0, got {prior_games}")
    _check_indices(labels, n_trajectories)
    wins = np.zeros(n_trajectories)
    games = np.zeros(n_trajectories)
    np.add.at(wins, labels.first, labels.label)
    np.add.at(wins, labels.second, 1.0 - labels.label)
    np.add.at(games, labels.first, 1.0)
    np.add.at(games, labels.second, 1.0)
    return (wins + 0.5 * prior_games) / (games + prior_games)


def top_fraction(scores: np.ndarray, fraction: float) -> np.ndarray:
    """Indices of the best `fraction` of trajectories, best first (at least one).

    The count is round(fraction * n); ties keep the lower index first (stable sort).
    """
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 1 or len(scores) == 0:
        raise ValueError(f"scores must be a non-empty 1-d array, got shape {scores.shape}")
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    count = max(1, int(round(fraction * len(scores))))
    return np.argsort(-scores, kind="stable")[:count]


def _check_indices(labels: PreferenceLabels, n_trajectories: int) -> None:
    if not isinstance(labels, PreferenceLabels):
        raise TypeError(f"labels must be PreferenceLabels, got {type(labels).__name__}")
    if n_trajectories < labels.n_trajectories:
        raise ValueError(f"n_trajectories={n_trajectories} but the labels index {labels.n_trajectories} trajectories")
