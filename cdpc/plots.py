"""One figure style for the whole study, and the figures themselves.

Every figure function takes tidy data (pandas DataFrames or plain arrays computed by the
method) and returns a matplotlib Figure, so a figure can be redrawn from the stored
metrics alone. `save` writes PNG and PDF atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures are files

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.patches import FancyArrowPatch, Rectangle

from cdpc.io import atomic_path

# Okabe–Ito: readable by colour-blind readers, distinct in greyscale print.
PALETTE = {
    "CDPC": "#0072B2",
    "DCC": "#D55E00",
    "CMD": "#009E73",
    "CAT-TR": "#CC79A7",
    "SAC-Off-TR": "#E69F00",
    "SAC-Off-RM": "#56B4E9",
    "BC": "#999999",
    "expert": "#000000",
}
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


# ----------------------------------------------------------------- gridworld


def draw_grid(ax, world, labels: list[str], path: np.ndarray | None = None, color: str = "#0072B2", title: str = "") -> None:
    """A grid with a label in each cell, treasure and goal marked, and a path as arrows."""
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
        # Right of and below the centre, so vertical arrows miss the labels.
        centres = [(world.cells[s][1] + 0.7, n - 1 - world.cells[s][0] + 0.42) for s in path]
        for (x0, y0), (x1, y1) in zip(centres[:-1], centres[1:]):
            ax.add_patch(FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=14, lw=2.2, color=color, shrinkA=9, shrinkB=9))
    ax.set_xlim(0, n)
    ax.set_ylim(0, n)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title)


def plot_cii_example(world, trajectory: np.ndarray, decoded: list[tuple[str, np.ndarray, float]]) -> plt.Figure:
    """Fig. 1: a target trajectory τ and its decodings by φ_α and φ_β, with their returns."""
    fig, axes = plt.subplots(1, 1 + len(decoded), figsize=(3.3 * (1 + len(decoded)), 3.6))
    target_labels = [world.binary_label(s) for s in range(world.n_states)]
    source_labels = [world.decimal_label(s) for s in range(world.n_states)]
    draw_grid(axes[0], world, target_labels, trajectory, color="#444444", title="target domain (binary): τ")
    colors = ["#0072B2", "#D55E00", "#CC79A7"]
    for ax, (name, states, ret), color in zip(axes[1:], decoded, colors):
        draw_grid(ax, world, source_labels, states, color=color, title=f"source (decimal): {name}(τ)\nreturn = {ret:g}")
    fig.suptitle("Both decoders have zero dynamics-cycle loss; only preferences tell them apart", y=1.02)
    return fig


def plot_dcc_enumeration(losses: np.ndarray, n_zero: int, n_consistent: int, n_preference_consistent_all: int) -> plt.Figure:
    """The DCC loss over all n! decoders, and what preferences keep of the zero-loss ones."""
    counts = pd.Series(losses).value_counts().sort_index()
    fig, (ax_hist, ax_bar) = plt.subplots(1, 2, figsize=(9.5, 3.4), gridspec_kw={"width_ratios": [2.2, 1]})
    ax_hist.bar(counts.index, counts.values, width=0.8, color="#888888")
    ax_hist.bar([0], [counts.get(0, 0)], width=0.8, color=PALETTE["DCC"])
    ax_hist.set_yscale("log")
    ax_hist.set_ylim(bottom=0.7)
    ax_hist.annotate(f"{counts.get(0, 0)} decoders", xy=(0, counts.get(0, 0)), xytext=(6, 30), textcoords="offset points",
                     color=PALETTE["DCC"], arrowprops={"arrowstyle": "->", "color": PALETTE["DCC"]})
    ax_hist.set_xlabel("DCC loss of the decoder (best action bijection)")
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
    ax_bar.set_title(f"preferences alone keep {n_preference_consistent_all:,}", fontsize=9)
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


METHOD_LABELS = {
    "cdpc": "CDPC (random shooting)", "cdpc_no_pref": "CDPC w/o L_pref", "untrained_decoder": "untrained decoder",
    "cdpc_cem": "CDPC + CEM", "cdpc_mppi": "CDPC + MPPI", "bc": "BC", "expert": "target expert",
    "random": "uniform random", "zero_action": "zero action", "bc_top_10": "BC-top-10%", "bc_top_20": "BC-top-20%",
    "bc_top_50": "BC-top-50%", "sac_off_tr": "SAC-Off-TR", "sac_off_rm": "SAC-Off-RM",
    "dcc": "DCC (pi_src through its maps)", "cmd": "CMD (pi_src through its maps)", "cat_tr": "CAT-TR (PPO)",
    "naive_cdpc": "naive CDPC (action encoder)",
    "mpc_dcc": "planner + DCC decoder", "mpc_cmd": "planner + CMD decoder", "mpc_cat_tr": "planner + CAT decoder",
}
METHOD_COLORS = {
    "cdpc": PALETTE["CDPC"], "cdpc_no_pref": "#D55E00", "untrained_decoder": "#BBBBBB", "cdpc_cem": "#009E73",
    "cdpc_mppi": "#CC79A7", "bc": PALETTE["BC"], "expert": PALETTE["expert"], "random": "#E69F00",
    "zero_action": "#56B4E9", "bc_top_10": "#AAAAAA", "bc_top_20": "#888888", "bc_top_50": "#666666",
    "sac_off_tr": PALETTE["SAC-Off-TR"], "sac_off_rm": PALETTE["SAC-Off-RM"],
    # DCC's own vermillion is CDPC-without-L_pref's here: a darker shade keeps the two apart
    "dcc": "#8C3B00", "cmd": PALETTE["CMD"], "cat_tr": PALETTE["CAT-TR"], "naive_cdpc": "#882255",
    "mpc_dcc": "#8C3B00", "mpc_cmd": PALETTE["CMD"], "mpc_cat_tr": PALETTE["CAT-TR"],
}


REFERENCE_STYLES = {"expert": ("#000000", "--"), "BC": (PALETTE["BC"], ":"), "chance": ("#888888", ":"),
                    "zero action": ("#56B4E9", "-.")}


def mean_and_interval(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and 95% t-interval over seeds (a point when there is one seed)."""
    from scipy import stats

    values = np.asarray(values, dtype=np.float64)
    mean = float(values.mean())
    if len(values) < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values)))
    return mean, mean - half, mean + half


def plot_decoder_curve(curve: pd.DataFrame, reference: dict[str, float], title: str, value: str = "return_mean",
                       ylabel: str = "average validation return", methods: list[str] | None = None,
                       xlabel: str = "decoder training iterations", per_seed: bool = False) -> plt.Figure:
    """Fig. 6 / 7: `value` against decoder training iterations, mean and 95% band over seeds.

    curve: method, seed, iteration, `value`; reference: horizontal lines, e.g. {"expert": R}.
    per_seed: also each seed's own curve (thin), where a band over few seeds says little.
    """
    fig, ax = plt.subplots(figsize=(5.2, 3.4))
    methods = methods or list(dict.fromkeys(curve["method"]))
    _draw_curves(ax, curve, reference, value, methods)
    if per_seed:
        for method in methods:
            for index, (_, group) in enumerate(curve[curve["method"] == method].groupby("seed")):
                ax.plot(group["iteration"], group[value], color=METHOD_COLORS.get(method), lw=0.8, alpha=0.6,
                        ls="--", label="each seed" if index == 0 else None)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize="small")
    fig.tight_layout()
    return fig


def plot_curves_by_method(curve: pd.DataFrame, reference: dict[str, float], title: str, xlabels: dict[str, str],
                          value: str = "return_mean", ylabel: str = "average validation return") -> plt.Figure:
    """Fig. 6 with every method: one panel per method (its own training axis), one shared y.

    Methods train for different budgets in different units (decoder steps, DCC steps, PPO
    timesteps), so each gets its x axis; xlabels: method -> that axis's label, in panel order.
    """
    methods = [m for m in xlabels if m in set(curve["method"])]
    fig, axes = plt.subplots(1, len(methods), figsize=(3.3 * len(methods) + 0.6, 3.4), sharey=True, squeeze=False)
    for ax, method in zip(axes[0], methods):
        _draw_curves(ax, curve, reference, value, [method])
        ax.set_xlabel(xlabels[method])
        ax.set_title(METHOD_LABELS.get(method, method), fontsize="medium")
    axes[0, 0].set_ylabel(ylabel)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles[1:], labels[1:], fontsize="small", loc="lower center", ncol=len(reference),
               bbox_to_anchor=(0.5, -0.02))
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig


def _draw_curves(ax, curve: pd.DataFrame, reference: dict[str, float], value: str, methods: list[str]) -> None:
    """Mean and 95% band over seeds of each method's `value` per iteration, and reference lines."""
    for method in methods:
        group = curve[curve["method"] == method]
        stats_ = [(it, *mean_and_interval(g[value])) for it, g in group.groupby("iteration")]
        iterations, mean, low, high = (np.array(x) for x in zip(*stats_))
        color = METHOD_COLORS.get(method)
        ax.plot(iterations, mean, marker="o", ms=3, color=color, label=METHOD_LABELS.get(method, method))
        ax.fill_between(iterations, low, high, color=color, alpha=0.2, lw=0)
    for name, level in reference.items():
        color, style = REFERENCE_STYLES.get(name, ("#888888", "-."))
        ax.axhline(level, color=color, ls=style, lw=1, label=name)


def plot_coordinate_errors(errors: pd.DataFrame, coordinates: list[str], title: str,
                           returns: dict[str, float]) -> plt.Figure:
    """The no-CII check: each run's error per source coordinate (grouped bars), its return in the legend.

    errors: run, coordinate, error (MSE / variance; 0 exact, ~1 no better than the mean).
    """
    runs = list(dict.fromkeys(errors["run"]))
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    width = 0.8 / len(runs)
    x = np.arange(len(coordinates))
    colors = plt.get_cmap("tab10").colors
    for index, run in enumerate(runs):
        values = errors[errors["run"] == run].sort_values("coordinate")["error"].to_numpy()
        ax.bar(x + (index - (len(runs) - 1) / 2) * width, values, width, color=colors[index % len(colors)],
               label=f"{run} (return {returns[run]:.1f})")
    ax.axhline(1.0, color="#888888", ls=":", lw=1)
    ax.set_xticks(x, coordinates, rotation=30, ha="right")
    ax.set_ylabel("error of G (MSE / variance)")
    ax.set_title(title)
    ax.legend(fontsize="small", ncol=2)
    fig.tight_layout()
    return fig


def plot_method_bars(summary: pd.DataFrame, title: str, ylabel: str,
                     reference: dict[str, float] | None = None) -> plt.Figure:
    """One bar per method with its 95% interval. summary: method, mean, low, high."""
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(summary) + 1.5), 3.4))
    x = np.arange(len(summary))
    colors = [METHOD_COLORS.get(m, "#777777") for m in summary["method"]]
    ax.bar(x, summary["mean"], color=colors, alpha=0.85)
    ax.errorbar(x, summary["mean"], yerr=[summary["mean"] - summary["low"], summary["high"] - summary["mean"]],
                fmt="none", ecolor="#222222", capsize=3, lw=1)
    for name, level in (reference or {}).items():
        color, style = REFERENCE_STYLES.get(name, ("#444444", "-."))
        ax.axhline(level, color=color, ls=style, lw=1, label=name)
    if reference:
        ax.legend(fontsize="small")
    ax.set_xticks(x, [METHOD_LABELS.get(m, m) for m in summary["method"]], rotation=30, ha="right")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_method_intervals(summary: pd.DataFrame, title: str, xlabel: str,
                          reference: dict[str, float] | None = None) -> plt.Figure:
    """Each method's mean (dot) and 95% interval (line), one row per method, best on top.

    summary: method, mean, low, high. Returns are negative on Reacher, so dots read better
    than bars hanging from 0; `reference` adds vertical lines (e.g. the expert's level).
    """
    summary = summary.sort_values("mean")
    fig, ax = plt.subplots(figsize=(6.0, 0.32 * len(summary) + 1.3))
    y = np.arange(len(summary))
    for row, (method, mean, low, high) in enumerate(summary[["method", "mean", "low", "high"]].itertuples(index=False)):
        color = METHOD_COLORS.get(method, "#777777")
        ax.plot([low, high], [row, row], color=color, lw=2.5, solid_capstyle="butt")
        ax.plot(mean, row, "o", color=color, ms=5)
    for name, level in (reference or {}).items():
        color, style = REFERENCE_STYLES.get(name, ("#444444", "-."))
        ax.axvline(level, color=color, ls=style, lw=1, label=name)
    if reference:
        ax.legend(fontsize="small", loc="lower left")
    ax.set_yticks(y, [METHOD_LABELS.get(m, m) for m in summary["method"]])
    ax.set_xlabel(xlabel)
    ax.set_title(title)
    fig.tight_layout()
    return fig
