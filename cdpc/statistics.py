"""The paired statistics of every comparison the study states (claims table, Table 3).

Every method of a task runs on the same learning seeds and the same evaluation initial
states, so a comparison X − Y is a matrix of differences [seeds, initial states]. Its
interval must cover both sources of spread: `crossed_bootstrap` resamples seeds and initial
states together. Preference accuracy is one number per decoder and seed: `seed_t_interval`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

BOOTSTRAP_REPS, BOOTSTRAP_SEED = 10_000, 0


def crossed_bootstrap(differences: np.ndarray, reps: int = BOOTSTRAP_REPS,
                      seed: int = BOOTSTRAP_SEED) -> tuple[float, float, float]:
    """Mean and 95% percentile interval of differences[seeds, initial states], resampling both axes.

    One draw picks seeds and initial states with replacement, independently, and keeps their
    crossing: a seed drawn twice brings all its initial states twice, as a second learning run
    would. The same draws serve every comparison of the same shape (the generator is reseeded
    per call).
    """
    differences = np.asarray(differences, dtype=np.float64)
    if differences.ndim != 2 or 0 in differences.shape:
        raise ValueError(f"differences must be [seeds, initial states], got shape {differences.shape}")
    rng = np.random.default_rng(seed)
    n_seeds, n_states = differences.shape
    seed_draws = rng.integers(0, n_seeds, size=(reps, n_seeds))
    state_draws = rng.integers(0, n_states, size=(reps, n_states))
    means = differences[seed_draws[:, :, None], state_draws[:, None, :]].mean(axis=(1, 2))
    low, high = np.quantile(means, [0.025, 0.975])
    return float(differences.mean()), float(low), float(high)


def interval_table(matrices: dict[str, np.ndarray]) -> pd.DataFrame:
    """`crossed_bootstrap` of each method's returns [seeds, initial states]: one row per method,
    mean, low, high, seeds, episodes (the same draws for every method of the same shape)."""
    return pd.DataFrame([{"method": method, **dict(zip(("mean", "low", "high"), crossed_bootstrap(matrix))),
                          "seeds": np.shape(matrix)[0], "episodes": np.shape(matrix)[1]}
                         for method, matrix in matrices.items()])


def seed_t_interval(differences: np.ndarray) -> tuple[float, float, float]:
    """Mean and 95% t-interval over seeds of per-seed differences (NaNs with fewer than two)."""
    mean = float(np.mean(differences))
    if len(differences) < 2:
        return mean, float("nan"), float("nan")
    half = stats.t.ppf(0.975, len(differences) - 1) * stats.sem(differences)
    return mean, mean - half, mean + half


CROSSED_NOTE = "95% crossed bootstrap over seeds and initial states"


# ------------------------------------------------------------------ learning curves on a common axis
# Methods train for different budgets in different units (decoder steps, DCC's steps, PPO's
# timesteps), so a curve is read against the share of its own budget, 0 to 1.

BUDGET_GRID = np.linspace(0.0, 1.0, 11)


def curve_on_budget(iterations: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A curve's values at BUDGET_GRID: checkpoints at iterations / the last one, linearly interpolated."""
    iterations, values = np.asarray(iterations, dtype=np.float64), np.asarray(values, dtype=np.float64)
    if iterations.ndim != 1 or len(iterations) < 2 or iterations.shape != values.shape or iterations[-1] <= 0:
        raise ValueError(f"a curve needs two or more checkpoints up to a positive budget, got {iterations}")
    return np.interp(BUDGET_GRID, iterations / iterations[-1], values)


def curve_speed(iterations: np.ndarray, values: np.ndarray) -> float:
    """The mean value over the budget (the area under the curve on the common axis): higher is faster."""
    return float(np.trapezoid(curve_on_budget(iterations, values), BUDGET_GRID))


def curve_instability(iterations: np.ndarray, values: np.ndarray) -> float:
    """The mean absolute change between neighbouring grid points over the second half of the budget:
    lower is more stable (a curve that has settled moves little)."""
    late = curve_on_budget(iterations, values)[BUDGET_GRID >= 0.5]
    return float(np.abs(np.diff(late)).mean())
