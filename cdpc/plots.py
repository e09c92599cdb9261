"""One figure style for the whole study, and the figures themselves.

Every figure function takes tidy data (pandas DataFrames or plain arrays computed by the
method) and returns a matplotlib Figure, so a figure can be redrawn from the stored
metrics alone. `show` is how a notebook ends a figure: it saves it (PNG and PDF,
atomically, when given a path), shows it inline and closes it, so an executed notebook
embeds each figure once and no stale figure reappears later.

No backend is forced: in a notebook matplotlib uses the kernel's inline backend, in a
plain process (tests, scripts) its headless default. Saved files do not depend on it.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import FancyArrowPatch, Rectangle

from cdpc.io import atomic_path
from cdpc.methods import PALETTE, decoders, method_color, method_label, planner_method

OUTCOME_COLORS = {
    "true correspondence": "#009E73",
    "CII twin (transpose)": "#D55E00",
    "other": "#BBBBBB",
}
TREASURE_COLOR = "#E69F00"
GOAL_COLOR = "#009E73"


def apply_style() -> None:
    plt.rcParams.update(
        {
            "figure.dpi": 110,
            "savefig.dpi": 200,
            "savefig.bbox": "tight",
            "font.size": 10,
            "axes.titlesize": 11,
            "axes.labelsize": 10,
            "axes.spines.top": False,
            "axes.spines.right": False,
            "axes.grid": False,
            "legend.frameon": False,
            "pdf.fonttype": 42,  # embed TrueType: text stays text in the PDF
        }
    )


def save(fig: plt.Figure, stem: str | os.PathLike) -> list[Path]:
    """Write `stem`.png and `stem`.pdf (atomically); return the paths."""
    written = []
    for suffix in (".png", ".pdf"):
        path = Path(stem).with_suffix(suffix)
        with atomic_path(path) as tmp:
            # No creation date in the PDF: the same figure gives the same bytes (and DVC hash).
            metadata = {"CreationDate": None} if suffix == ".pdf" else None
            fig.savefig(tmp, format=suffix[1:], metadata=metadata)
        written.append(path)
    return written


def show(fig: plt.Figure, stem: str | os.PathLike | None = None) -> None:
    """Save `fig` at `stem` (.png and .pdf) when given, show it in the notebook, close it."""
    if stem is not None:
        save(fig, stem)
    if _in_kernel():
        from IPython.display import display

        display(fig)
    plt.close(fig)


def _in_kernel() -> bool:
    """True inside a Jupyter kernel (JupyterLab, papermill), where display() embeds an image."""
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


# ----------------------------------------------------------------- gridworld


DECODING_COLORS = ["#0072B2", "#D55E00", "#CC79A7", "#56B4E9"]
BROKEN_STEP_COLOR = "#CC0000"


def draw_grid(ax, world, labels: list[str], path: np.ndarray | None = None, color: str = "#0072B2", title: str = "",
              broken: np.ndarray | None = None) -> None:
    """A grid with a label in each cell, treasure and goal marked, and a path as arrows.

    `broken` (bool per step of `path`) draws the steps the dynamics cannot make dashed red.
    """
    n = world.size
    for s in range(world.n_states):
        r, c = world.cells[s]
        face = {world.treasure: TREASURE_COLOR, world.goal: GOAL_COLOR}.get(s, "white")
        ax.add_patch(Rectangle((c, n - 1 - r), 1, 1, facecolor=face, alpha=0.25 if face != "white" else 1, edgecolor="#444444"))
        # The label sits in the top-left corner, clear of the arrows through the centres.
        ax.text(c + 0.06, n - 1 - r + 0.86, labels[s], ha="left", va="center", fontsize=8, family="monospace")
    tr, tc = world.cells[world.treasure]
    gr, gc = world.cells[world.goal]
    ax.text(tc + 0.5, n - 1 - tr + 0.1, "treasure +0.5", ha="center", fontsize=7, color="#8a5a00")
    ax.text(gc + 0.5, n - 1 - gr + 0.1, "goal +1", ha="center", fontsize=7, color="#006b4e")
    ax.text(0.3, n - 1 + 0.1, "start", ha="center", fontsize=7, color="#444444")
    if path is not None:
        broken = np.zeros(max(len(path) - 1, 0), bool) if broken is None else np.asarray(broken, bool)
        # Right of and below the centre, so vertical arrows miss the labels.
        centres = [(world.cells[s][1] + 0.7, n - 1 - world.cells[s][0] + 0.42) for s in path]
        ax.plot(*centres[0], "o", color=color, ms=6)  # where the path starts
        for (x0, y0), (x1, y1), bad in zip(centres[:-1], centres[1:], broken):
            style = {"color": BROKEN_STEP_COLOR, "linestyle": "--"} if bad else {"color": color}
            ax.add_patch(FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=14, lw=2.2, shrinkA=9, shrinkB=9,
                                         **style))
    ax.set_xlim(0, n)
    ax.set_ylim(0, n)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title)


def plot_decodings(world, rows: list[tuple[np.ndarray, str, list[tuple]]], title: str = "") -> plt.Figure:
    """Target trajectories and their decodings, one row each.

    rows: (target trajectory, its panel title, decoded panels), each decoded panel
    (title, decoded states, broken steps or None, colour or None). The target panels use
    the binary labels, the decoded ones the source's decimal labels; a dot marks where a
    path starts, and broken steps (the source cannot make them) are dashed red.
    """
    columns = 1 + max(len(panels) for _, _, panels in rows)
    fig, axes = plt.subplots(len(rows), columns, figsize=(3.3 * columns, 3.6 * len(rows)), squeeze=False)
    target_labels = [world.binary_label(s) for s in range(world.n_states)]
    source_labels = [world.decimal_label(s) for s in range(world.n_states)]
    for row_axes, (trajectory, target_title, panels) in zip(axes, rows):
        draw_grid(row_axes[0], world, target_labels, trajectory, color="#444444", title=target_title)
        for ax, (name, states, broken, color), default in zip(row_axes[1:], panels, DECODING_COLORS):
            draw_grid(ax, world, source_labels, states, color=color or default, title=name, broken=broken)
        for ax in row_axes[1 + len(panels):]:
            ax.axis("off")
    if title:
        fig.suptitle(title, y=0.92 + 0.14 / len(rows))
    return fig


def plot_cii_example(world, trajectory: np.ndarray, decoded: list[tuple[str, np.ndarray, float]]) -> plt.Figure:
    """Fig. 1: a target trajectory τ and its decodings by φ_α and φ_β, with their returns."""
    decodings = [(f"source (decimal): {name}⁻¹(τ)\nreturn = {ret:g}", states, None, None) for name, states, ret in decoded]
    # the transition form of the loss; with an optimal π_src's action (Eq. 3) φ_α would not be at zero
    return plot_decodings(world, [(trajectory, "target domain (binary): τ", decodings)],
                          title="Both decoders have zero dynamics-cycle loss (transition form, best action map);\n"
                                "only the returns of the decoded trajectories, i.e. preferences, tell them apart")


def plot_dcc_enumeration(losses: np.ndarray, n_zero: int, n_consistent: int, n_preference_consistent_all: int) -> plt.Figure:
    """The DCC loss over all n! decoders, and what preferences keep of the zero-loss ones."""
    counts = pd.Series(losses).value_counts().sort_index()
    fig, (ax_hist, ax_bar) = plt.subplots(1, 2, figsize=(9.5, 3.4), gridspec_kw={"width_ratios": [2.2, 1]})
    ax_hist.bar(counts.index, counts.values, width=0.8, color="#888888")
    ax_hist.bar([0], [counts.get(0, 0)], width=0.8, color=PALETTE["DCC"])
    ax_hist.set_yscale("log")
    ax_hist.set_ylim(bottom=0.7)
    # the label sits above the short bars left of the hump (data coordinates, log y)
    ax_hist.annotate(f"{counts.get(0, 0)} decoders", xy=(0, counts.get(0, 0)), xytext=(2, 3000),
                     textcoords="data", color=PALETTE["DCC"], arrowprops={"arrowstyle": "->", "color": PALETTE["DCC"]})
    ax_hist.set_xlabel("DCC loss of the decoder (Σ squared cell distances, best action bijection)")
    ax_hist.set_ylabel("number of decoders")
    ax_hist.set_title(f"all {len(losses):,} decoders: {n_zero} at zero loss")
    bars = {
        "zero DCC loss": n_zero,
        "zero DCC loss and\npreference consistent": n_consistent,
    }
    ax_bar.bar(list(bars), list(bars.values()), color=[PALETTE["DCC"], PALETTE["CDPC"]])
    for i, v in enumerate(bars.values()):
        ax_bar.text(i, v + 0.05, str(v), ha="center", va="bottom")
    ax_bar.set_ylim(0, max(bars.values()) + 0.8)
    ax_bar.set_yticks(range(0, max(bars.values()) + 1))
    ax_bar.set_ylabel("decoders")
    ax_bar.set_title(f"both are needed: preferences alone\nkeep {n_preference_consistent_all:,} of the {len(losses):,} decoders",
                     fontsize=9)
    fig.tight_layout()
    return fig


def plot_recovery(runs: pd.DataFrame) -> plt.Figure:
    """Share of learned decoders (argmax) by outcome, per objective. runs: method, outcome."""
    share = pd.crosstab(runs["method"], runs["outcome"], normalize="index")
    share = share.reindex(columns=[c for c in OUTCOME_COLORS if c in share.columns])
    counts = runs.groupby("method").size()
    fig, ax = plt.subplots(figsize=(5.6, 3.2))
    left = np.zeros(len(share))
    for outcome in share.columns:
        ax.barh(share.index, share[outcome], left=left, color=OUTCOME_COLORS[outcome], label=outcome)
        for y, (l, v) in enumerate(zip(left, share[outcome])):
            if v >= 0.08:
                ax.text(l + v / 2, y, f"{v:.0%}", ha="center", va="center", color="white", fontweight="bold")
        left += share[outcome].to_numpy()
    ax.set_yticks(range(len(share)), [f"{m}\n({counts[m]} runs)" for m in share.index])
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of random initialisations")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25), ncol=3, fontsize=8)
    ax.set_title("learned tabular decoders: which correspondence they find")
    fig.tight_layout()
    return fig


def plot_gridworld_training(training: pd.DataFrame, anneal_end: float, at_truth: dict[str, float] | None = None) -> plt.Figure:
    """The learned decoders' training loss per step: median and interquartile range over runs.

    training: step, and per method M the columns M (median), M_q25, M_q75. anneal_end: the
    step where the entropy bonus reaches 0 (shaded before). at_truth: per method the loss
    of the true correspondence (drawn dotted), where a run that finds it ends.
    """
    methods = [c for c in training.columns if c != "step" and not c.endswith(("_q25", "_q75"))]
    fig, ax = plt.subplots(figsize=(6.2, 3.4))
    ax.axvspan(training["step"].min(), anneal_end, color="#EEEEEE", lw=0)
    ax.text(anneal_end / 2, 0.03, "entropy bonus on, annealed to 0", transform=ax.get_xaxis_transform(),
            ha="center", va="bottom", fontsize=8, color="#666666")
    for method in methods:
        color = PALETTE.get(method)
        ax.plot(training["step"], training[method], color=color, lw=1.6, label=f"{method} (median)")
        if f"{method}_q25" in training:
            ax.fill_between(training["step"], training[f"{method}_q25"], training[f"{method}_q75"], color=color, alpha=0.2, lw=0)
        if at_truth and method in at_truth:
            ax.axhline(at_truth[method], color=color, ls=":", lw=1.2, label=f"{method} at the truth: {at_truth[method]:.3g}")
    ax.set_yscale("symlog", linthresh=1e-2)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("gradient step")
    ax.set_ylabel("training loss\n(without the entropy bonus)")
    ax.set_title("learned tabular decoders: loss over training (band: middle half of the runs)", fontsize=10)
    ax.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ experts


def plot_learning_curve(curve: pd.DataFrame, title: str, reference: float | None = None) -> plt.Figure:
    """Evaluation return vs environment steps. curve: step, return_mean, return_std."""
    fig, ax = plt.subplots(figsize=(5.2, 3.2))
    ax.plot(curve["step"], curve["return_mean"], color=PALETTE["expert"], marker="o", ms=3)
    ax.fill_between(curve["step"], curve["return_mean"] - curve["return_std"],
                    curve["return_mean"] + curve["return_std"], color=PALETTE["expert"], alpha=0.15, lw=0)
    if reference is not None:
        ax.axhline(reference, color="#888888", ls="--", lw=1, label="reference")
        ax.legend()
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return (mean ± std)")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_return_histogram(episodes: pd.DataFrame, title: str) -> plt.Figure:
    """Episode returns by behaviour. episodes: return, behaviour ('expert' | 'random')."""
    fig, ax = plt.subplots(figsize=(5.2, 3.2))
    colors = {"expert": PALETTE["expert"], "random": PALETTE["BC"]}
    bins = np.histogram_bin_edges(episodes["return"], bins=40)
    for behaviour, group in episodes.groupby("behaviour"):
        ax.hist(group["return"], bins=bins, alpha=0.6, color=colors.get(behaviour), label=f"{behaviour} ({len(group)})")
    ax.set_xlabel("episode return (true reward)")
    ax.set_ylabel("episodes")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return fig


def plot_model_losses(curves: pd.DataFrame, title: str) -> plt.Figure:
    """Training loss per iteration of each model (log scale). curves: model, iteration, loss."""
    fig, ax = plt.subplots(figsize=(5.2, 3.2))
    for model, group in curves.groupby("model", sort=False):
        smooth = group["loss"].rolling(50, min_periods=1).mean()
        ax.plot(group["iteration"], smooth, label=model)
    ax.set_yscale("log")
    ax.set_xlabel("minibatch step")
    ax.set_ylabel("training loss (normalised MSE, smoothed)")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    return fig


def plot_decoder_training(log: pd.DataFrame, accuracy: pd.DataFrame, title: str) -> plt.Figure:
    """The loss terms per step (left) and held-out preference accuracy per checkpoint (right).

    log: iteration, pref, dcc, rec; accuracy: iteration, preference_accuracy.
    """
    fig, (left, right) = plt.subplots(1, 2, figsize=(8.4, 3.2))
    for term, label in (("pref", "L_pref"), ("dcc", "L_dcc"), ("rec", "L_rec")):
        left.plot(log["iteration"], log[term].rolling(20, min_periods=1).mean(), label=label)
    left.set_yscale("log")
    left.set_xlabel("decoder training iterations")
    left.set_ylabel("loss (smoothed)")
    left.legend()
    right.plot(accuracy["iteration"], accuracy["preference_accuracy"], marker="o", ms=3, color=PALETTE["CDPC"])
    right.axhline(0.5, color="#888888", ls=":", lw=1)
    right.set_ylim(0, 1)
    right.set_xlabel("decoder training iterations")
    right.set_ylabel("held-out preference accuracy")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


REFERENCE_STYLES = {"expert": ("#000000", "--"), "BC": (PALETTE["BC"], ":"), "chance": ("#888888", ":"),
                    "zero action": ("#444444", "-.")}
# What a curve's shaded band is, said on every figure that draws one.
BANDS = {"t": "band: 95% t-interval over seeds", "range": "band: the seeds' range (min to max)"}


def mean_and_interval(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and 95% t-interval over seeds (a point when there is one seed)."""
    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    mean = float(values.mean())
    if len(values) < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values)))
    return mean, mean - half, mean + half


def curve_note(curve: pd.DataFrame, methods: list[str], band: str, episodes: int | None = None) -> str:
    """'mean of 3 seeds (5 validation episodes each); band: ...' for the curves of `methods`."""
    seeds = curve[curve["method"].isin(methods)]["seed"].nunique()
    if seeds == 1:  # no band to speak of
        return f"one seed ({episodes} validation episodes)" if episodes else "one seed"
    each = f" ({episodes} validation episodes each)" if episodes else ""
    return f"mean of {seeds} seeds{each}; {BANDS[band]}"


def _titled(ax, title: str, note: str | None) -> None:
    """The title, and under it in small grey type what the figure's averages and intervals are."""
    ax.set_title(title, pad=16 if note else 6)
    if note:
        ax.text(0.5, 1.01, note, transform=ax.transAxes, ha="center", va="bottom", fontsize="small", color="#444444")


def plot_decoder_curve(curve: pd.DataFrame, reference: dict[str, float], title: str, value: str = "return_mean",
                       ylabel: str = "average validation return", methods: list[str] | None = None,
                       xlabel: str = "decoder training iterations", per_seed: bool = False,
                       episodes: int | None = None) -> plt.Figure:
    """Fig. 6 / 7: `value` against decoder training iterations, mean and band over seeds.

    curve: method, seed, iteration, `value`; reference: horizontal lines, e.g. {"expert": R}.
    per_seed: each seed's own curve too (dashed), and the seeds' range as the band, where a
    t-interval over few, far-apart seeds would reach values no seed had. episodes: the
    validation episodes behind each point, for the note under the title.
    """
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    methods = methods or list(dict.fromkeys(curve["method"]))
    band = "range" if per_seed else "t"
    _draw_curves(ax, curve, reference, value, methods, band)
    if per_seed:
        for method in methods:
            for index, (_, group) in enumerate(curve[curve["method"] == method].groupby("seed")):
                ax.plot(group["iteration"], group[value], color=method_color(method), lw=0.8, alpha=0.6,
                        ls="--", label="each seed" if index == 0 else None)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    _titled(ax, title, curve_note(curve, methods, band, episodes))
    # beside the axes: a legend inside would cover a band somewhere
    ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    return fig


def plot_curves_by_method(curve: pd.DataFrame, reference: dict[str, float], title: str, xlabels: dict[str, str],
                          value: str = "return_mean", ylabel: str = "average validation return",
                          titles: dict[str, str] | None = None, episodes: int | None = None) -> plt.Figure:
    """Fig. 6 with every method: one panel per method (its own training axis), one shared y.

    Methods train for different budgets in different units (decoder steps, DCC steps, PPO
    timesteps), so each gets its x axis; xlabels: method -> that axis's label, in panel order;
    titles: method -> panel title (default: the method labels of cdpc.methods). Two panels a row.
    """
    methods = [m for m in xlabels if m in set(curve["method"])]
    columns = min(2, len(methods))
    rows = -(-len(methods) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.7 * columns + 0.5, 2.9 * rows + 1.0), sharey=True,
                             squeeze=False)
    for ax, method in zip(axes.flat, methods):
        _draw_curves(ax, curve, reference, value, [method])
        ax.set_xlabel(xlabels[method])
        ax.set_title(titles.get(method, method) if titles else method_label(method), fontsize="medium")
    for ax in axes.flat[len(methods):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles[1:], labels[1:], fontsize="small", loc="lower center", ncol=len(reference),
               bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(f"{title}\n{curve_note(curve, methods, 't', episodes)}", fontsize="medium")
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def _draw_curves(ax, curve: pd.DataFrame, reference: dict[str, float], value: str, methods: list[str],
                 band: str = "t") -> None:
    """Mean and band (see BANDS) over seeds of each method's `value` per iteration, and reference lines."""
    if band not in BANDS:
        raise ValueError(f"band must be one of {', '.join(BANDS)}, got {band!r}")
    for method in methods:
        group = curve[curve["method"] == method]
        rows = []
        for iteration, g in group.groupby("iteration"):
            mean, low, high = mean_and_interval(g[value])
            if band == "range":
                low, high = float(g[value].min()), float(g[value].max())
            rows.append((iteration, mean, low, high))
        iterations, mean, low, high = (np.array(x) for x in zip(*rows))
        color = method_color(method)
        ax.plot(iterations, mean, marker="o", ms=3, color=color, label=method_label(method))
        ax.fill_between(iterations, low, high, color=color, alpha=0.2, lw=0)
    for name, level in reference.items():
        color, style = REFERENCE_STYLES.get(name, ("#888888", "-."))
        ax.axhline(level, color=color, ls=style, lw=1, label=name)


def plot_coordinate_errors(errors: pd.DataFrame, coordinates: list[str], title: str,
                           returns: dict[str, float]) -> plt.Figure:
    """The no-CII check: each run's error per source coordinate (grouped bars), its return in the legend.

    errors: run, coordinate, error (MSE / variance; 0 exact, ~1 no better than the mean).
    Runs named like a method (DCC, CMD) get its colour; returns: each run's mapped return.
    """
    runs = list(dict.fromkeys(errors["run"]))
    others = iter(["#000000", "#999999", "#E69F00", "#CC79A7", "#56B4E9", "#F0A470"])
    colors = {run: PALETTE[run] if run in PALETTE else next(others) for run in runs}
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    width = 0.8 / len(runs)
    x = np.arange(len(coordinates))
    for index, run in enumerate(runs):
        values = errors[errors["run"] == run].sort_values("coordinate")["error"].to_numpy()
        # a run with no error has no visible bars: the legend says so
        exact = ", error ≈ 0 everywhere" if float(np.max(values)) < 0.01 else ""
        ax.bar(x + (index - (len(runs) - 1) / 2) * width, values, width, color=colors[run],
               label=f"{run} (return {returns[run]:.1f}{exact})")
    ax.axhline(1.0, color="#888888", ls=":", lw=1, label="1: no better than the mean")
    ax.set_xticks(x, coordinates, rotation=30, ha="right")
    ax.set_ylabel("error of G (MSE / variance)")
    ax.set_title(title)
    ax.legend(fontsize="small", ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.3))  # under the ticks
    fig.tight_layout()
    return fig


def plot_method_bars(summary: pd.DataFrame, title: str, ylabel: str,
                     reference: dict[str, float] | None = None, labels: dict[str, str] | None = None,
                     points: pd.DataFrame | None = None, note: str | None = None) -> plt.Figure:
    """One bar per method with its 95% interval. summary: method, mean, low, high.

    labels: method -> tick label (default: the method labels of cdpc.methods); points: method, value rows drawn as
    dots on the bars (e.g. each seed's); note: what the bars and intervals are, under the title.
    """
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(summary) + 2.5), 3.4))
    x = np.arange(len(summary))
    colors = [method_color(m, "#777777") for m in summary["method"]]
    ax.bar(x, summary["mean"], color=colors, alpha=0.85)
    ax.errorbar(x, summary["mean"], yerr=[summary["mean"] - summary["low"], summary["high"] - summary["mean"]],
                fmt="none", ecolor="#222222", capsize=3, lw=1)
    if points is not None:
        for index, method in enumerate(summary["method"]):
            values = points.loc[points["method"] == method, "value"].to_numpy()
            offsets = np.linspace(-0.15, 0.15, len(values)) if len(values) > 1 else np.zeros(len(values))
            ax.plot(index + offsets, values, "o", ms=3.5, color="#222222", label="each seed" if index == 0 else None)
    for name, level in (reference or {}).items():
        color, style = REFERENCE_STYLES.get(name, ("#444444", "-."))
        ax.axhline(level, color=color, ls=style, lw=1, label=name)
    if reference or points is not None:
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_xticks(x, [labels.get(m, m) if labels else method_label(m) for m in summary["method"]], rotation=30,
                  ha="right")
    ax.set_ylabel(ylabel)
    _titled(ax, title, note)
    fig.tight_layout()
    return fig


def plot_method_intervals(summary: pd.DataFrame, title: str, xlabel: str,
                          reference: dict[str, float] | None = None, note: str | None = None,
                          zoom: tuple[float, float] | None = None) -> plt.Figure:
    """Each method's mean (dot) and 95% interval (line), one row per method, best on top.

    summary: method, mean, low, high. Returns are negative on Reacher, so dots read better
    than bars hanging from 0; `reference` adds vertical lines (e.g. the expert's level);
    note: what the intervals are, under the title. zoom: (low, high) of a second panel with
    the same rows, for methods the full scale squeezes together (rows outside it are cut).
    """
    if zoom is not None and not (np.all(np.isfinite(zoom)) and zoom[0] < zoom[1]):
        raise ValueError(f"zoom must be finite (low, high) with low < high, got {zoom}")
    summary = summary.sort_values("mean")
    panels = 2 if zoom else 1
    fig, axes = plt.subplots(1, panels, figsize=(6.0 + 3.6 * (panels - 1), 0.32 * len(summary) + 1.6),
                             sharey=True, squeeze=False, gridspec_kw={"width_ratios": [1.0, 1.1][:panels]})
    y = np.arange(len(summary))
    for ax in axes[0]:
        for row, (method, mean, low, high) in enumerate(
                summary[["method", "mean", "low", "high"]].itertuples(index=False)):
            color = method_color(method, "#777777")
            ax.plot([low, high], [row, row], color=color, lw=2.5, solid_capstyle="butt")
            ax.plot(mean, row, "o", color=color, ms=5)
        for name, level in (reference or {}).items():
            color, style = REFERENCE_STYLES.get(name, ("#444444", "-."))
            ax.axvline(level, color=color, ls=style, lw=1, label=name)
        ax.set_xlabel(xlabel)
    axes[0, 0].set_yticks(y, [method_label(m) for m in summary["method"]])
    if zoom:
        axes[0, 1].set_xlim(*zoom)
        axes[0, 1].set_title("zoomed in", fontsize="medium")
        axes[0, 0].set_title("full scale", fontsize="medium")
        fig.suptitle(f"{title}\n{note}" if note else title, fontsize="medium")
    else:
        _titled(axes[0, 0], title, note)
    if reference:  # beside the last panel, clear of every row
        axes[0, -1].legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ sweeps

# A sweep's planners are the CDPC decoder in each planner: their rows in the other figures.


def _finish_task_panels(fig: plt.Figure, axes, tasks: list[str], title: str, note: str) -> plt.Figure:
    """One panel per task in a row: each named by its task (one panel: the task in the title),
    the note under the title, the legend beside the last panel."""
    if len(tasks) == 1:
        _titled(axes[0, 0], f"{tasks[0]}: {title}", note)
    else:
        for ax, task in zip(axes[0], tasks):
            ax.set_title(task, fontsize="medium")
        fig.suptitle(f"{title}\n{note}", fontsize="medium")
    axes[0, -1].legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    return fig


def sweep_note(seeds: int, episodes: int) -> str:
    """What a sweep figure's points and bands are, for its note under the title."""
    if seeds * episodes == 1:
        return "one seed, one validation episode: no band"
    return (f"mean of {seeds} seeds × {episodes} validation episodes; "
            f"band: 95% t-interval over the {seeds * episodes} returns")


def plot_sweep(summary: pd.DataFrame, key: str, title: str, note: str, current: float | None = None) -> plt.Figure:
    """Validation return against a swept key's value, one line per planner, one panel per task.

    summary: task, method (a planner), value, mean, low, high. The values tried sit evenly
    spaced (a sweep's grid often holds 0 and values decades apart); current: the value
    params.yaml has, a dotted line where it is among them.
    """
    tasks = list(dict.fromkeys(summary["task"]))
    values = sorted(summary["value"].unique())
    position = {value: index for index, value in enumerate(values)}
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks) + 0.8, 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for method, group in summary[summary["task"] == task].groupby("method", sort=False):
            group = group.sort_values("value")
            x = group["value"].map(position)
            name = planner_method(method)
            color = method_color(name)
            ax.plot(x, group["mean"], marker="o", ms=4, color=color, label=method_label(name))
            ax.fill_between(x, group["low"], group["high"], color=color, alpha=0.2, lw=0)
        if current in position:
            ax.axvline(position[current], color="#444444", ls=":", lw=1, label=f"params.yaml: {current:g}")
        ax.set_xticks(range(len(values)), [f"{v:g}" for v in values])
        ax.set_xlabel(f"{key} (the values tried)")
        ax.set_ylabel("average validation return")
    return _finish_task_panels(fig, axes, tasks, title, note)


# ------------------------------------------------------------------ Table 3: a noisy dynamics model


def plot_model_noise(summary: pd.DataFrame, reference: pd.DataFrame, title: str, note: str) -> plt.Figure:
    """CDPC's final return against the noise α on its model, one panel per task (App. F.1, Table 3).

    summary: task, alpha, mean, low, high (CDPC through the noisy model); reference: task,
    method, mean, low, high of methods that use no model (SAC-Off-TR), a level and its band.
    The α tried sit evenly spaced (0 and values decades apart).
    """
    tasks = list(dict.fromkeys(summary["task"]))
    alphas = sorted(summary["alpha"].unique())
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.0 * len(tasks) + 1.6, 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        rows = summary[summary["task"] == task].sort_values("alpha")
        x = rows["alpha"].map({alpha: index for index, alpha in enumerate(alphas)})
        color = method_color("cdpc")
        ax.plot(x, rows["mean"], marker="o", ms=4, color=color, label=f"{method_label('cdpc')}, noisy model")
        ax.fill_between(x, rows["low"], rows["high"], color=color, alpha=0.2, lw=0)
        for level in reference[reference["task"] == task].itertuples():
            other = method_color(level.method, "#777777")
            ax.axhline(level.mean, color=other, ls="--", lw=1.2, label=f"{method_label(level.method)}, no model")
            ax.axhspan(level.low, level.high, color=other, alpha=0.12, lw=0)
        ax.set_xticks(range(len(alphas)), [f"{alpha:g}" for alpha in alphas])
        ax.set_xlabel("α: noise std / the dimension's range in D_tar")
        ax.set_ylabel("final true return")
    return _finish_task_panels(fig, axes, tasks, title, note)


# ------------------------------------------------------------------ the decoder on what the planner asks

RANKING_PANELS = {
    "imagined": "rank correlation, planner's scores\n(imagined candidates) vs true return",
    "real": "rank correlation, decoded return\nof the real candidates vs true return",
    "gain_share": "share of the best candidate's gain\nthat the planner's pick gets",
    "preference_accuracy": "held-out preference accuracy\n(whole D_tar trajectories)",
}


def plot_candidate_ranking(summary: pd.DataFrame, title: str, note: str) -> plt.Figure:
    """Each decoder's within-state rank correlations beside its preference accuracy, one panel each.

    summary: method, metric (a key of RANKING_PANELS), mean, low, high; one row per decoder in
    each panel, the same order in all (the first panel's, best on top).
    """
    order = summary[summary["metric"] == "imagined"].sort_values("mean", na_position="first")["method"].tolist()
    fig, axes = plt.subplots(1, len(RANKING_PANELS), figsize=(14.0, 0.36 * len(order) + 1.9), sharey=True)
    for ax, (metric, label) in zip(axes, RANKING_PANELS.items()):
        rows = summary[summary["metric"] == metric].set_index("method").loc[order]
        for row, (method, r) in enumerate(rows.iterrows()):
            color = method_color(method, "#777777")
            ax.plot([r["low"], r["high"]], [row, row], color=color, lw=2.5, solid_capstyle="butt")
            ax.plot(r["mean"], row, "o", color=color, ms=5)
        ax.axvline(0.5 if metric == "preference_accuracy" else 0.0, color="#444444", ls=":", lw=1)
        ax.set_xlabel(label, fontsize="small")
    axes[0].set_yticks(range(len(order)), [decoders().get(m, m) for m in order])  # the decoders' names
    fig.suptitle(f"{title}\n{note}", fontsize="medium")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ data sweeps (Fig. 5, 9, 10)

def plot_data_sweep(summary: pd.DataFrame, curves: pd.DataFrame, references: pd.DataFrame, title: str,
                    key_label: str, value_name: str, note: str, curve_note: str, current) -> plt.Figure:
    """Each method's final return against a D_tar key (left), and CDPC's decoder curve at each value (right).

    summary: value, method, mean, low, high (a line per method, in their order; CDPC's interval a
    band, the others' bars, set apart a little so that none hides another); curves: value,
    iteration, return_mean (CDPC's validation curve, mean over seeds); references: method, mean,
    low, high of methods that do not learn from D_tar (a level and its band). The values sit
    evenly spaced; `current` (params.yaml's, the main study's runs) is marked.
    """
    values = sorted(summary["value"].unique())
    position = {value: index for index, value in enumerate(values)}
    fig, (left, right) = plt.subplots(1, 2, figsize=(12.0, 4.0), gridspec_kw={"width_ratios": [1.3, 1]})
    others = [m for m in dict.fromkeys(summary["method"]) if m != "cdpc"]
    for method, rows in summary.groupby("method", sort=False):
        rows = rows.sort_values("value")
        color = method_color(method, "#777777")
        if method == "cdpc":
            x = rows["value"].map(position)
            left.plot(x, rows["mean"], marker="o", ms=5, lw=2.2, color=color, label=method_label(method), zorder=3)
            left.fill_between(x, rows["low"], rows["high"], color=color, alpha=0.18, lw=0)
        else:
            x = rows["value"].map(position) + 0.28 * ((others.index(method) + 0.5) / len(others) - 0.5)
            left.errorbar(x, rows["mean"], yerr=[rows["mean"] - rows["low"], rows["high"] - rows["mean"]],
                          marker="o", ms=3, lw=1.0, elinewidth=0.8, capsize=1.5, color=color,
                          label=method_label(method))
    for level in references.itertuples():
        color = method_color(level.method, "#777777")
        left.axhline(level.mean, color=color, ls="--", lw=1.2, label=f"{method_label(level.method)} (no D_tar)")
        left.axhspan(level.low, level.high, color=color, alpha=0.08, lw=0)
    left.set_xticks(range(len(values)), [f"{value:g}" + ("\n(main study)" if value == current else "")
                                         for value in values])
    left.set_xlabel(key_label)
    left.set_ylabel("final true target return")
    left.set_title(f"final return\n{note}", fontsize="small")
    left.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    shades = plt.cm.viridis(np.linspace(0.0, 0.9, len(values)))
    for shade, value in zip(shades, values):
        rows = curves[curves["value"] == value].sort_values("iteration")
        right.plot(rows["iteration"], rows["return_mean"], color=shade, lw=1.5, label=f"{value:g}")
    right.set_xlabel("decoder training iterations")
    right.set_ylabel("average validation return")
    right.set_title(f"CDPC's decoder curve at each {value_name}\n{curve_note}", fontsize="small")
    right.legend(title=value_name, fontsize="x-small", title_fontsize="x-small", loc="lower right")
    fig.suptitle(title, fontsize="medium")
    fig.tight_layout()
    return fig
