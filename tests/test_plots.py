"""The figure helpers: what each band is, labels, seed dots, the zoomed panel, colours (synthetic data)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from cdpc import methods, plots


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def curve(values_by_seed: dict[int, list[float]], method: str = "cdpc") -> pd.DataFrame:
    return pd.DataFrame([{"method": method, "seed": seed, "iteration": 10 * i, "return_mean": v}
                         for seed, values in values_by_seed.items() for i, v in enumerate(values)])


def band_of(ax) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the one fill_between band on `ax`."""
    (band,) = ax.collections
    vertices = pd.DataFrame(band.get_paths()[0].vertices, columns=["x", "y"])
    edges = vertices.groupby("x")["y"].agg(["min", "max"]).sort_index()  # the polygon's lower and upper edge
    return edges["min"].to_numpy(), edges["max"].to_numpy()


SEEDS = {0: [-10.0, -5.0], 1: [-20.0, -7.0], 2: [-60.0, -9.0]}


def test_the_band_is_a_t_interval_by_default_and_the_seeds_range_with_per_seed_curves():
    data = curve(SEEDS)
    t_fig = plots.plot_decoder_curve(data, {}, "t", episodes=5)
    low, high = band_of(t_fig.axes[0])
    for i in range(2):
        mean, lo, hi = plots.mean_and_interval([SEEDS[s][i] for s in SEEDS])
        assert (low[i], high[i]) == pytest.approx((lo, hi))
    assert high[0] > 0  # a t-band over 3 far-apart seeds reaches returns no seed had...
    range_fig = plots.plot_decoder_curve(data, {}, "range", per_seed=True, episodes=5)
    low, high = band_of(range_fig.axes[0])
    assert list(low) == [-60.0, -9.0] and list(high) == [-10.0, -5.0]  # ...the seeds' range does not
    notes = [[t.get_text() for t in fig.axes[0].texts] for fig in (t_fig, range_fig)]
    assert notes == [[f"mean of 3 seeds (5 validation episodes each); {plots.BANDS['t']}"],
                     [f"mean of 3 seeds (5 validation episodes each); {plots.BANDS['range']}"]]


def test_one_seed_has_no_band_to_name():
    assert plots.curve_note(curve({0: [-10.0, -5.0]}), ["cdpc"], "t", episodes=5) == "one seed (5 validation episodes)"


def test_an_unknown_band_is_refused():
    fig, ax = plt.subplots()
    with pytest.raises(ValueError, match="band must be one of t, range"):
        plots._draw_curves(ax, curve(SEEDS), {}, "return_mean", ["cdpc"], band="sd")


def test_the_legend_of_a_curve_sits_outside_the_axes():
    fig = plots.plot_decoder_curve(curve(SEEDS), {"expert": -4.0}, "legend")
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 >= ax.get_window_extent().x1


def test_bars_take_labels_and_a_dot_per_seed():
    summary = pd.DataFrame({"method": ["cdpc", "dcc"], "mean": [0.75, 0.5], "low": [0.7, 0.4], "high": [0.8, 0.6]})
    points = pd.DataFrame({"method": ["cdpc"] * 3 + ["dcc"] * 3, "value": [0.7, 0.75, 0.8, 0.4, 0.5, 0.6]})
    fig = plots.plot_method_bars(summary, "accuracy", "accuracy", reference={"chance": 0.5},
                                 labels=methods.decoders(), points=points, note="mean of 3 seeds")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["CDPC", "DCC"]
    dots = [line for line in ax.lines if line.get_marker() == "o"]
    assert sorted(np.concatenate([d.get_ydata() for d in dots])) == sorted(points["value"])
    assert "mean of 3 seeds" in [t.get_text() for t in ax.texts]


def test_the_zoomed_panel_shows_the_same_rows_in_a_narrower_range():
    summary = pd.DataFrame({"method": ["cdpc", "bc", "dcc"], "mean": [-8.0, -9.0, -30.0],
                            "low": [-8.2, -9.3, -35.0], "high": [-7.8, -8.7, -25.0]})
    fig = plots.plot_method_intervals(summary, "returns", "return", reference={"expert": -7.0}, note="note",
                                      zoom=(-9.5, -6.5))
    full, zoomed = fig.axes[:2]
    assert zoomed.get_xlim() == (-9.5, -6.5)
    assert full.get_xlim()[0] < -35.0
    assert [t.get_text() for t in full.get_yticklabels()] == ["DCC (π_src through its maps)", "BC",
                                                              "CDPC (random shooting)"]
    fig.canvas.draw()
    assert zoomed.get_legend().get_window_extent().x0 >= zoomed.get_window_extent().x1  # beside, not on, the rows


@pytest.mark.parametrize("zoom", [(float("nan"), -7.0), (-7.0, -9.0)])
def test_a_zoom_that_is_no_range_is_refused(zoom):
    summary = pd.DataFrame({"method": ["cdpc"], "mean": [-8.0], "low": [-8.2], "high": [-7.8]})
    with pytest.raises(ValueError, match="zoom must be finite"):
        plots.plot_method_intervals(summary, "returns", "return", zoom=zoom)


def test_coordinate_error_runs_named_like_methods_get_their_colours():
    errors = pd.DataFrame([{"run": run, "coordinate": c, "error": e}
                           for run, scale in (("DCC", 1.0), ("CMD", 0.5), ("truth", 0.0)) for c, e in
                           enumerate(scale * np.array([1.0, 2.0]))])
    fig = plots.plot_coordinate_errors(errors, ["x", "y"], "errors", {"DCC": -20.0, "CMD": -8.0, "truth": -4.7})
    ax = fig.axes[0]
    from matplotlib.colors import to_rgba

    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "truth (return -4.7, error ≈ 0 everywhere)" in labels
    dcc = next(c for c in ax.containers if c.get_label().startswith("DCC"))
    assert dcc.patches[0].get_facecolor() == to_rgba(plots.PALETTE["DCC"])
    cmd = next(c for c in ax.containers if c.get_label().startswith("CMD"))
    assert cmd.patches[0].get_facecolor() == to_rgba(plots.PALETTE["CMD"])
