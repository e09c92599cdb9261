# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python (cdpc)
#     language: python
#     name: cdpc
# ---

# %% [markdown]
# # CDPC and its baselines for one task, over seeds: Fig. 6, 7, 8, 12 and the planners compared
#
# Everything here is redrawn from the per-seed metrics of the `evaluate` stage and of the
# baselines' stages (`baselines`, `sac_off_tr`, `dcc`, `cmd`, `cat_tr`, `naive_cdpc`), in
# `metrics/cdpc/<task>/seed<k>/`: no model runs in this notebook. A baseline stage that has
# not run is left out of the figures.
#
# Intervals: final returns get a 95% crossed bootstrap over seeds and initial states
# (`cdpc.statistics`: every method ran the same evaluation initial states with every seed, and
# both are resampled, so an interval covers both spreads), and so do the paired differences;
# curves and accuracies get a 95% t-interval over seeds.

# %% tags=["parameters"]
task = "reacher-3joints"
seeds = [0, 1, 2, 3, 4]

# %%
from cdpc.stage import check_inputs

check_inputs("cdpc_figures", task)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import numpy as np
import pandas as pd
from IPython.display import display

from cdpc import config, evaluate, methods, plots, results
from cdpc.io import write_json, write_text
from cdpc.paths import project_root
from cdpc.results import StageResults
from cdpc.statistics import CROSSED_NOTE, interval_table
from cdpc.study import TaskFiles

config.validate_study([task], seeds)
files = TaskFiles(project_root(), task)
plots.apply_style()

# every method stage that ran for every seed, in the order of the summary's rows
stages = [stage for stage in results.STAGES if all(StageResults(files, s, stage).exists() for s in seeds)]
returns = pd.concat([StageResults(files, s, stage).read_returns().assign(seed=s) for stage in stages for s in seeds],
                    ignore_index=True)
curves = pd.concat([StageResults(files, s, stage).read_curve().assign(seed=s)
                    for stage in stages if stage in results.CURVES for s in seeds], ignore_index=True)
per_seed = {s: {stage: StageResults(files, s, stage).read_metrics() for stage in stages} for s in seeds}
method_names = list(dict.fromkeys(returns["method"]))
curve = curves[curves["method"].isin(["cdpc", "cdpc_no_pref"])]
print("stages found:", ", ".join(stages))

# %% [markdown]
# ## Final returns: every method, mean and 95% interval

# %%
matrices = {m: returns[returns["method"] == m].pivot(index="seed", columns="episode", values="return").to_numpy()
            for m in method_names}
summary = interval_table(matrices)
random_return, expert_return = summary.set_index("method").loc[["random", "expert"], "mean"]
zero_return = summary.set_index("method").loc["zero_action", "mean"]
for column in ("mean", "low", "high"):
    summary[f"normalized_{column}"] = evaluate.normalized_score(summary[column], random_return, expert_return)
    # the same with the zero action as 0: on Reacher random actions are a flattering floor
    summary[f"zero_normalized_{column}"] = evaluate.normalized_score(summary[column], zero_return, expert_return)
# one accuracy per decoder: a baseline's planner row ("mpc_dcc") shares its decoder's ("dcc")
accuracy = pd.DataFrame([{"method": m, "seed": s, "preference_accuracy": metrics["methods"][m]["preference_accuracy"]}
                         for s in seeds for metrics in per_seed[s].values() for m in methods.decoders()
                         if "preference_accuracy" in metrics["methods"].get(m, {})])
accuracy_summary = pd.DataFrame([{"method": m, **dict(zip(("mean", "low", "high"),
                                                          plots.mean_and_interval(g["preference_accuracy"])))}
                                 for m, g in accuracy.groupby("method", sort=False)])
display(summary.round(3))
display(accuracy_summary.round(3))

# %% [markdown]
# ## The claims checked (issue 5's targets)
#
# CDPC must beat the BC policy it plans around, the ablation without L_pref, and the same
# planner with an untrained decoder, each by more than the 95% intervals (CDPC's lower bound
# above the other's upper bound). Two targets say how close it comes to the target expert, on
# scales that can fail: a score of at least 0.9 with the zero action as 0 (on Reacher, uniform
# random actions lose ~−60, mostly control cost, so on the random-normalised scale the zero
# action itself scores 0.85), and at least half of the gap from its BC proposal to the expert
# closed.

# %%
by_method = summary.set_index("method")
checks = {f"cdpc_above_{other}": bool(by_method.loc["cdpc", "low"] > by_method.loc[other, "high"])
          for other in ("bc", "cdpc_no_pref", "untrained_decoder")}
gap_share = float(evaluate.normalized_score(by_method.loc["cdpc", "mean"], by_method.loc["bc", "mean"],
                                            by_method.loc["expert", "mean"]))  # 0 at BC, 1 at the expert
checks["cdpc_zero_normalized_score_at_least_0.9"] = bool(by_method.loc["cdpc", "zero_normalized_mean"] >= 0.9)
checks["cdpc_closes_half_the_gap_from_bc_to_expert"] = bool(gap_share >= 0.5)

# The same comparisons paired: every method ran the same initial states, so the per-episode
# difference CDPC − other (bootstrapped the same way) removes what the initial states share.
paired = interval_table({other: matrices["cdpc"] - matrices[other]
                         for other in ("bc", "cdpc_no_pref", "untrained_decoder")})
paired_checks = {f"cdpc_paired_above_{row.method}": bool(row.low > 0) for row in paired.itertuples()}
display(paired.round(3))
{**checks, "gap_share_from_bc_to_expert": round(gap_share, 3)}, paired_checks

# %% [markdown]
# ## Fig. 6: decoder performance (validation return vs decoder training iterations)

# %%
# the curves run on the validation episodes: so do their reference levels
references = {name: float(np.mean([per_seed[s]["evaluate"]["validation_references"][key] for s in seeds]))
              for name, key in (("expert", "expert"), ("BC", "bc"))}
validation_episodes = per_seed[seeds[0]]["evaluate"]["validation_episodes"]
episodes = per_seed[seeds[0]]["evaluate"]["episodes"]
fig6 = plots.plot_decoder_curve(curve, references, methods=["cdpc"], title=f"{task}: decoder performance",
                                episodes=validation_episodes)
files.outputs.figures.mkdir(parents=True, exist_ok=True)
plots.show(fig6, files.outputs.figures / "fig6_decoder_performance")

# %% [markdown]
# Every method with a state decoder, each in the same planner (the BC proposal and target
# dynamics are CDPC's; only the decoder changes), along its own training: CDPC's decoder
# steps, DCC's and CMD's map-training steps, CAT-TR's PPO timesteps. DCC's curve is flat in
# stretches: its schedule alternates phases, and while it trains the action maps its state
# map (the decoder scored here) is frozen.

# %%
fig6_all = plots.plot_curves_by_method(curves, references, f"{task}: decoder performance of every method",
                                       methods.decoder_curves(), episodes=validation_episodes)
plots.show(fig6_all, files.outputs.figures / "fig6_decoder_performance_all")

# %% [markdown]
# ## Fig. 7: with and without L_pref

# %%
fig7 = plots.plot_decoder_curve(curve, references, methods=["cdpc", "cdpc_no_pref"],
                                title=f"{task}: ablation of L_pref", episodes=validation_episodes)
plots.show(fig7, files.outputs.figures / "fig7_without_preferences")

# %% [markdown]
# ## Fig. 8: preference accuracy of the decoders (held-out pairs)

# %%
fig8 = plots.plot_method_bars(accuracy_summary, f"{task}: preference accuracy of each decoder",
                              "held-out preference accuracy", reference={"chance": 0.5},
                              labels=methods.decoders(),
                              points=accuracy.rename(columns={"preference_accuracy": "value"}),
                              note=f"mean of {len(seeds)} seeds, 95% t-interval over seeds")
plots.show(fig8, files.outputs.figures / "fig8_preference_accuracy")
fig8b = plots.plot_decoder_curve(curve, {"chance": 0.5}, value="preference_accuracy",
                                 ylabel="held-out preference accuracy", methods=["cdpc", "cdpc_no_pref"],
                                 title=f"{task}: preference accuracy during training")
plots.show(fig8b, files.outputs.figures / "fig8_preference_accuracy_curve")
fig8c = plots.plot_curves_by_method(curves, {"chance": 0.5}, f"{task}: preference accuracy along training",
                                    methods.decoder_curves(), value="preference_accuracy",
                                    ylabel="held-out preference accuracy", titles=methods.decoder_panels())
plots.show(fig8c, files.outputs.figures / "fig8_preference_accuracy_all")

# %% [markdown]
# ## Fig. 12: the naive method of App. B (π_src through CDPC's decoder and an action encoder)
#
# Its return along the action encoder's training (validation episodes; iteration 0 is the
# untrained encoder), with the expert's and BC's levels on the same episodes; the seeds'
# own curves dashed, and the band is their range (a t-band over three seeds this far apart
# would reach returns above 0, which Reacher cannot give).

# %%
if "naive_cdpc" in stages:
    fig12 = plots.plot_decoder_curve(curves, references, methods=["naive_cdpc"],
                                     title=f"{task}: naive CDPC (App. B)",
                                     xlabel=methods.METHODS["naive_cdpc"].curve_axis, per_seed=True,
                                     episodes=validation_episodes)
    plots.show(fig12, files.outputs.figures / "fig12_naive_cdpc")

# %% [markdown]
# ## The planners compared, and every method's final return

# %%
final_note = f"mean of {len(seeds)} seeds × {episodes} evaluation episodes; {CROSSED_NOTE}"
planners = [m for m in ("cdpc", "cdpc_cem", "cdpc_mppi") if m in matrices]
fig_planners = plots.plot_method_intervals(summary[summary["method"].isin(planners)], f"{task}: planners",
                                           "final true target return", note=final_note,
                                           reference={"BC": by_method.loc["bc", "mean"], "expert": expert_return})
plots.show(fig_planners, files.outputs.figures / "planners")
# uniform random actions (about −60 on Reacher, mostly control cost) would squash the scale;
# the zoomed panel spreads out the methods above the zero action
others = summary[summary["method"] != "random"]
close = others[others["mean"] > zero_return]
zoom = None  # no zoom where fewer than two methods beat the zero action (e.g. at smoke scale)
if len(close) >= 2:
    pad = 0.04 * (close["high"].max() - close["low"].min())
    zoom = (close["low"].min() - pad, close["high"].max() + pad)
fig_all = plots.plot_method_intervals(
    others, f"{task}: final return of every method (uniform random: {random_return:.1f})",
    "final true target return", note=final_note, reference={"expert": expert_return, "zero action": zero_return},
    zoom=zoom)
plots.show(fig_all, files.outputs.figures / "final_returns")

# %%
# CAT-TR's budget of target interactions, reported beside its return (every other method: 0)
interactions = {m: int(np.mean([per_seed[s]["cat_tr"]["methods"][m]["target_interactions"] for s in seeds]))
                for m in ("cat_tr",) if "cat_tr" in stages}
summary["target_interactions"] = summary["method"].map(interactions).fillna(0).astype(int)
files.outputs.summary(".csv").parent.mkdir(parents=True, exist_ok=True)
write_text(files.outputs.summary(".csv"), summary.to_csv(index=False))
write_json(files.outputs.summary(".json"), {
    "task": task, "seeds": seeds, "episodes": int(summary["episodes"].iloc[0]),
    "interval": f"final returns and paired differences: {CROSSED_NOTE}; accuracies: 95% t-interval over seeds",
    "methods": {row.method: {"mean": row.mean, "low": row.low, "high": row.high,
                             "normalized_score": row.normalized_mean,
                             "zero_normalized_score": row.zero_normalized_mean} for row in summary.itertuples()},
    "preference_accuracy": {row.method: {"mean": row.mean, "low": row.low, "high": row.high}
                            for row in accuracy_summary.itertuples()},
    "target_interactions": {m: v for m, v in interactions.items()},
    "targets": checks,
    "gap_share_from_bc_to_expert": gap_share,
    "paired_differences": {row.method: {"mean": row.mean, "low": row.low, "high": row.high}
                           for row in paired.itertuples()},
    "paired_targets": paired_checks,
})
