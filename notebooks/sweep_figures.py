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
# # A planner sweep over seeds: validation return against the swept value, and the value it would choose
#
# Redrawn from the conditions of stage `sweep_<name>@TASK-SEED-VALUE`
# (`metrics/sweeps/<name>/<task>/seed<k>/<value>.json`, validation episodes only); nothing runs
# a model here.
#
# Each point is the mean of the returns of every seed and validation episode at that value;
# its interval is a 95% t-interval over those seeds × episodes returns, pooled (one sample of
# S·M). Every value ran the same validation initial states, so two values differ more
# reliably than two overlapping bands suggest. The value a sweep would choose is the one of
# best mean validation return, per task and planner; the metrics say where it is not the
# value params.yaml has (params.yaml is never changed here).

# %% tags=["parameters"]
sweep = "planner_noise"
key = "mpc.noise_std"
values = [0.0, 0.01, 0.05, 0.1, 0.3]
methods = ["random_shooting"]
tasks = ["reacher-3joints"]
seeds = [0, 1, 2]
episodes = 10
current = 0.05  # the key's value in params.yaml

# %%
from cdpc.stage import check_inputs

check_inputs("sweep_figures", sweep)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import json

import pandas as pd
from IPython.display import display

from cdpc import config, plots
from cdpc.io import write_json, write_text
from cdpc.paths import project_root
from cdpc.study import SweepFiles, condition_name

config.validate_section("sweeps", {sweep: {"key": key, "values": values, "methods": methods, "tasks": tasks,
                                           "seeds": seeds, "episodes": episodes}}, partial=True)
config.validate_study(tasks, seeds)
files = SweepFiles(project_root(), sweep)
plots.apply_style()

rows = []
for task in tasks:
    for seed in seeds:
        for value in values:
            path = files.condition(task, seed, value)
            condition = json.loads(path.read_text())
            # the path names the value; what else makes the condition must be this sweep's too
            found = {name: condition[name] for name in ("key", "value", "episodes")}
            if found != {"key": key, "value": value, "episodes": episodes} or set(condition["returns"]) != set(methods):
                raise ValueError(f"{path}: {found}, methods {sorted(condition['returns'])}; expected {key} = {value}, "
                                 f"{episodes} episodes, methods {sorted(methods)}")
            rows += [{"task": task, "seed": seed, "condition": condition_name(value), "method": method,
                      "episode": episode, "return": r}
                     for method in methods for episode, r in enumerate(condition["returns"][method])]
returns = pd.DataFrame(rows).groupby(["task", "method", "condition"])["return"]

# %% [markdown]
# ## Mean and 95% t-interval per value, and the value of best mean

# %%
summary = pd.DataFrame([
    {"task": task, "method": method, "value": value, "condition": name,
     **dict(zip(("mean", "low", "high"), plots.mean_and_interval(returns.get_group((task, method, name))))),
     "seeds": len(seeds), "episodes": episodes}
    for task in tasks for method in methods for value, name in ((v, condition_name(v)) for v in values)])
best = summary.loc[summary.groupby(["task", "method"], sort=False)["mean"].idxmax()]
summary["best"] = summary.index.isin(best.index)
as_given = {condition_name(v): v for v in values}  # the values as params.yaml has them (pandas' are numpy's)
choice = {task: {row.method: {"value": as_given[row.condition], "mean": row.mean, "params_value": current,
                              "differs_from_params": as_given[row.condition] != current}
                 for row in best[best["task"] == task].itertuples()} for task in tasks}
notes = [f"{task}, {method}: best mean validation return at {key} = {c['value']}; params.yaml has {current}"
         for task, by_method in choice.items() for method, c in by_method.items() if c["differs_from_params"]]
display(summary.round(3))
notes

# %%
fig = plots.plot_sweep(summary, key, f"validation return by {key} (sweep {sweep})",
                       plots.sweep_note(len(seeds), episodes), current=current)
files.outputs.figure.parent.mkdir(parents=True, exist_ok=True)
plots.show(fig, files.outputs.figure)

# %%
write_text(files.outputs.summary(".csv"), summary.to_csv(index=False))
write_json(files.outputs.summary(".json"), {
    "sweep": sweep, "key": key, "params_value": current, "methods": methods, "tasks": tasks, "seeds": seeds,
    "episodes": episodes,
    "interval": plots.sweep_note(len(seeds), episodes),
    "conditions": {task: {method: {row.condition: {"mean": row.mean, "low": row.low, "high": row.high}
                                   for row in summary[(summary["task"] == task)
                                                      & (summary["method"] == method)].itertuples()}
                          for method in methods} for task in tasks},
    "choice": choice,
    "notes": notes,
})
