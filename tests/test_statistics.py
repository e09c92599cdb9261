"""The paired statistics (cdpc.statistics): the crossed bootstrap covers seeds and initial states."""

from __future__ import annotations

import numpy as np
import pytest

from cdpc.statistics import crossed_bootstrap, interval_table, seed_t_interval


def test_the_crossed_bootstrap_sees_the_spread_of_either_axis():
    states = np.arange(20)
    by_seed = np.where(np.arange(3)[:, None] < 2, 1.5, -1.5) + 0 * states  # alike on every state
    by_state = np.where(states < 10, 5.0, -4.0)[None, :].repeat(3, axis=0)  # alike for every seed
    for differences in (by_seed, by_state):
        mean, low, high = crossed_bootstrap(differences)
        assert mean == pytest.approx(differences.mean()) and low < mean < high
    assert crossed_bootstrap(np.full((3, 5), 2.0)) == (2.0, 2.0, 2.0)


def test_it_is_deterministic_and_checks_its_shape():
    differences = np.random.default_rng(0).normal(size=(5, 50))
    assert crossed_bootstrap(differences) == crossed_bootstrap(differences)
    narrow = crossed_bootstrap(np.random.default_rng(1).normal(size=(5, 500)))
    assert narrow[2] - narrow[1] < crossed_bootstrap(differences)[2] - crossed_bootstrap(differences)[1]
    with pytest.raises(ValueError, match=r"\[seeds, initial states\], got shape \(4,\)"):
        crossed_bootstrap(np.zeros(4))


def test_the_table_has_one_row_per_method():
    table = interval_table({"a": np.zeros((2, 3)), "b": np.ones((2, 3))}).set_index("method")
    assert table.loc["b", ["mean", "low", "high", "seeds", "episodes"]].tolist() == [1.0, 1.0, 1.0, 2, 3]


def test_the_t_interval_needs_two_seeds():
    assert np.isnan(seed_t_interval(np.array([0.3]))[1])
    mean, low, high = seed_t_interval(np.array([0.1, 0.2, 0.3]))
    assert mean == pytest.approx(0.2) and low < mean < high


def test_curves_are_read_on_the_share_of_their_budget():
    from cdpc.statistics import curve_instability, curve_speed

    # the same curve at two budgets in other units: the same speed and instability
    assert curve_speed([0, 50, 100], [0.0, 1.0, 1.0]) == pytest.approx(0.75)
    assert curve_speed([0, 5000, 10000], [0.0, 1.0, 1.0]) == pytest.approx(0.75)
    assert curve_instability([0, 50, 100], [0.0, 1.0, 1.0]) == 0.0  # settled by half the budget
    assert curve_instability([0, 1, 2, 3, 4], [0, 1, 0, 1, 0]) == pytest.approx(0.32)
    with pytest.raises(ValueError, match="two or more checkpoints"):
        curve_speed([0], [1.0])
