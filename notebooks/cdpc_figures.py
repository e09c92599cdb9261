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
# # CDPC's results for one task, over seeds: Fig. 6, 7, 8 and the planners compared
#
# Everything here is redrawn from the per-seed metrics of the `evaluate` and `baselines`
# stages (`metrics/cdpc/<task>/seed<k>/`): no model runs in this notebook.
#
# Intervals: final returns get rliable's stratified-bootstrap 95% interval (strata: the
# evaluation episodes, which share their initial states across methods and seeds; seeds
# resampled within each); curves and accuracies get a 95% t-interval over seeds.

# %% tags=["parameters"]
task = "reacher-3joints"
seeds = [0, 1, 2]

# %%
import json

import numpy as np
import pandas as pd
from IPython.display import display

from cdpc import config, evaluate, plots
from cdpc.io import write_json, write_text
from cdpc.paths import project_root
from cdpc.study import TaskFiles

config.validate_section("study", {"tasks": [task], "seeds": seeds})
files = TaskFiles(project_root(), task)
plots.apply_style()

def seed_returns(seed: int) -> pd.DataFrame:
    """Per-episode returns of CDPC and the references, and of the baselines where they ran."""
    frames = [pd.read_csv(files.metrics(seed) / "returns.csv")]
    if (files.metrics(seed) / "baseline_returns.csv").exists():
        frames.append(pd.read_csv(files.metrics(seed) / "baseline_returns.csv"))
    return pd.concat(frames).assign(seed=seed)


returns = pd.concat([seed_returns(s) for s in seeds])
curve = pd.concat([pd.read_csv(files.metrics(s) / "curve.csv").assign(seed=s) for s in seeds])
per_seed = {s: json.loads((files.metrics(s) / "evaluation.json").read_text()) for s in seeds}
methods = list(dict.fromkeys(returns["method"]))

# %% [markdown]
# ## Final returns: every method, mean and 95% interval

# %%
matrices = {m: returns[returns["method"] == m].pivot(index="seed", columns="episode", values="return").to_numpy()
            for m in methods}
summary = evaluate.interval_estimates(matrices)
random_return, expert_return = summary.set_index("method").loc[["random", "expert"], "mean"]
zero_return = summary.set_index("method").loc["zero_action", "mean"]
for column in ("mean", "low", "high"):
    summary[f"normalized_{column}"] = evaluate.normalized_score(summary[column], random_return, expert_return)
    # the same with the zero action as 0: on Reacher random actions are a flattering floor
    summary[f"zero_normalized_{column}"] = evaluate.normalized_score(summary[column], zero_return, expert_return)
accuracy = pd.DataFrame([{"method": m, "seed": s, "preference_accuracy": per_seed[s]["methods"][m]["preference_accuracy"]}
                         for s in seeds for m in methods
                         if "preference_accuracy" in per_seed[s]["methods"].get(m, {})])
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
# above the other's upper bound), with a normalised score of at least 0.9.

# %%
by_method = summary.set_index("method")
checks = {f"cdpc_above_{other}": bool(by_method.loc["cdpc", "low"] > by_method.loc[other, "high"])
          for other in ("bc", "cdpc_no_pref", "untrained_decoder")}
checks["cdpc_normalized_score_at_least_0.9"] = bool(by_method.loc["cdpc", "normalized_mean"] >= 0.9)

# The same comparisons paired: every method ran the same initial states, so the per-episode
# difference CDPC − other (bootstrapped the same way) removes the spread between initial states.
paired = evaluate.interval_estimates({other: matrices["cdpc"] - matrices[other]
                                      for other in ("bc", "cdpc_no_pref", "untrained_decoder")})
paired_checks = {f"cdpc_paired_above_{row.method}": bool(row.low > 0) for row in paired.itertuples()}
display(paired.round(3))
checks, paired_checks

# %% [markdown]
# ## Fig. 6: decoder performance (validation return vs decoder training iterations)

# %%
# the curves run on the validation episodes: so do their reference levels
references = {name: float(np.mean([per_seed[s]["validation_references"][key] for s in seeds]))
              for name, key in (("expert", "expert"), ("BC", "bc"))}
fig6 = plots.plot_decoder_curve(curve, references, methods=["cdpc"], title=f"{task}: decoder performance")
files.figures.mkdir(parents=True, exist_ok=True)
plots.save(fig6, files.figures / "fig6_decoder_performance")

# %% [markdown]
# ## Fig. 7: with and without L_pref

# %%
fig7 = plots.plot_decoder_curve(curve, references, methods=["cdpc", "cdpc_no_pref"],
                                title=f"{task}: ablation of L_pref")
plots.save(fig7, files.figures / "fig7_without_preferences")

# %% [markdown]
# ## Fig. 8: preference accuracy of the decoders (held-out pairs)

# %%
fig8 = plots.plot_method_bars(accuracy_summary, f"{task}: preference accuracy", "held-out preference accuracy",
                              reference={"chance": 0.5})
plots.save(fig8, files.figures / "fig8_preference_accuracy")
fig8b = plots.plot_decoder_curve(curve, {"chance": 0.5}, value="preference_accuracy",
                                 ylabel="held-out preference accuracy", methods=["cdpc", "cdpc_no_pref"],
                                 title=f"{task}: preference accuracy during training")
plots.save(fig8b, files.figures / "fig8_preference_accuracy_curve")

# %% [markdown]
# ## The planners compared, and every method's final return

# %%
planners = [m for m in ("cdpc", "cdpc_cem", "cdpc_mppi") if m in matrices]
fig_planners = plots.plot_method_intervals(summary[summary["method"].isin(planners)], f"{task}: planners",
                                           "final true target return",
                                           reference={"BC": by_method.loc["bc", "mean"], "expert": expert_return})
plots.save(fig_planners, files.figures / "planners")
# uniform random actions (about −60 on Reacher, mostly control cost) would squash the scale
others = summary[summary["method"] != "random"]
fig_all = plots.plot_method_intervals(
    others, f"{task}: final return of every method (uniform random: {random_return:.1f})",
    "final true target return (mean, 95% interval)", reference={"expert": expert_return, "zero action": zero_return})
plots.save(fig_all, files.figures / "final_returns")

# %%
files.summary(".csv").parent.mkdir(parents=True, exist_ok=True)
write_text(files.summary(".csv"), summary.to_csv(index=False))
write_json(files.summary(".json"), {
    "task": task, "seeds": seeds, "episodes": int(summary["episodes"].iloc[0]),
    "methods": {row.method: {"mean": row.mean, "low": row.low, "high": row.high,
                             "normalized_score": row.normalized_mean,
                             "zero_normalized_score": row.zero_normalized_mean} for row in summary.itertuples()},
    "preference_accuracy": {row.method: {"mean": row.mean, "low": row.low, "high": row.high}
                            for row in accuracy_summary.itertuples()},
    "targets": checks,
    "paired_differences": {row.method: {"mean": row.mean, "low": row.low, "high": row.high}
                           for row in paired.itertuples()},
    "paired_targets": paired_checks,
})
