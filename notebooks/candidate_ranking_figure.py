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
# # The decoder on what the planner asks, over seeds
#
# Redrawn from stage `candidate_ranking@TASK-SEED` (`metrics/candidate_ranking/<task>/seed<k>.json`);
# nothing runs a model here. For each decoder: the mean over the states its planner visited on
# the validation episodes of the within-state rank correlations (`imagined`: the planner's own
# scores; `real`: the decoded return of the candidates' real states), the share of the best
# candidate's gain that the planner's pick gets, and held-out preference accuracy. Each
# interval is a 95% t-interval over the learning seeds (one number per seed).

# %% tags=["parameters"]
task = "reacher-3joints"
seeds = [0, 1, 2, 3, 4]

# %%
from cdpc.stage import check_inputs

check_inputs("candidate_ranking_figure", task)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import json

import pandas as pd

from cdpc import config, plots
from cdpc.io import write_json, write_text
from cdpc.paths import project_root
from cdpc.study import CandidateRankingFiles

config.validate_study([task], seeds)
files = CandidateRankingFiles(project_root(), task)
plots.apply_style()
runs = {seed: json.loads(files.run(seed, ".json").read_text()) for seed in seeds}
measured = all(run["measured"] for run in runs.values())  # the same env for every seed
METRICS = ("imagined", "real", "gain_share", "preference_accuracy")
per_seed = pd.DataFrame([{"seed": seed, "method": method, **values}
                         for seed, run in runs.items() for method, values in run["decoders"].items()],
                        columns=["seed", "method", *METRICS])
summary = pd.DataFrame([
    {"method": method, "metric": metric,
     **dict(zip(("mean", "low", "high"), plots.mean_and_interval(group[metric].to_numpy())))}
    for method, group in per_seed.groupby("method", sort=False) for metric in METRICS],
    columns=["method", "metric", "mean", "low", "high"])
summary.pivot(index="method", columns="metric", values="mean").round(3)

# %%
first = runs[seeds[0]]
note = (f"mean of {len(seeds)} seeds, {first['validation_episodes']} validation episodes each "
        f"({first['samples']} candidates of {first['horizon']} steps at each visited state); "
        + ("95% t-interval over seeds" if len(seeds) > 1 else "one seed: no interval"))
if not measured:
    note = "not measured: this target env cannot be set to an observation (cdpc.candidate_ranking.measurable)"
fig = plots.plot_candidate_ranking(summary, f"{task}: the decoder on the planner's question", note)
files.outputs.figure.parent.mkdir(parents=True, exist_ok=True)
plots.show(fig, files.outputs.figure)

# %%
write_text(files.outputs.summary(".csv"), summary.to_csv(index=False))
write_json(files.outputs.summary(".json"), {
    "task": task, "seeds": seeds, "measured": measured, "interval": note,
    "decoders": {method: {row.metric: {"mean": row.mean, "low": row.low, "high": row.high}
                          for row in group.itertuples()} for method, group in summary.groupby("method", sort=False)},
})
