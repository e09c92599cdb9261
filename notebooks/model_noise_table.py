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
# # Table 3: CDPC through a noisy dynamics model, beside SAC-Off-TR (App. F.1)
#
# Redrawn from the conditions of stage `model_noise@TASK-SEED-ALPHA`
# (`metrics/model_noise/<task>/seed<k>/<alpha>.json`) and SAC-Off-TR's returns of stage
# `sac_off_tr`; nothing runs a model here.
#
# Every condition ran the evaluation episodes, the initial states every method's final return
# uses, so each comparison is paired per (seed, initial state): CDPC at α against CDPC at α = 0
# (what the noise costs) and against SAC-Off-TR, which learns from the true reward and plans
# with no model. Each interval is a 95% crossed bootstrap over seeds and initial states
# (`cdpc.statistics`).

# %% tags=["parameters"]
model_noise = {"alphas": [0.0, 0.01, 0.05, 0.1, 0.2], "planner": "random_shooting", "tasks": ["reacher-3joints"],
               "seeds": [0, 1, 2, 3, 4]}

# %%
from cdpc.stage import check_inputs

check_inputs("model_noise_table")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import json

import pandas as pd
from IPython.display import Markdown, display

from cdpc import config, plots
from cdpc.io import write_json, write_text
from cdpc.paths import project_root
from cdpc.results import returns_matrix
from cdpc.statistics import CROSSED_NOTE, crossed_bootstrap
from cdpc.study import ModelNoiseFiles, TaskFiles

settings = config.validate_section("model_noise", model_noise)
config.validate_study(settings.tasks, settings.seeds)
zero = next(alpha for alpha in settings.alphas if alpha == 0)  # as params.yaml writes it (0 or 0.0): its file's name
root = project_root()
files = ModelNoiseFiles(root)
plots.apply_style()


def condition_returns(task: str, alpha: float) -> pd.DataFrame:
    """CDPC's returns at `alpha`, [seeds, initial states], each file checked against the settings."""
    rows = {}
    for seed in settings.seeds:
        path = files.condition(task, seed, alpha)
        condition = json.loads(path.read_text())
        found = {key: condition[key] for key in ("task", "seed", "alpha", "planner")}
        if found != {"task": task, "seed": seed, "alpha": alpha, "planner": settings.planner}:
            raise ValueError(f"{path}: {found}; expected {task}, seed {seed}, α = {alpha}, {settings.planner}")
        rows[seed] = condition["returns"]
    return pd.DataFrame.from_dict(rows, orient="index")


def model_free_returns(task: str) -> pd.DataFrame:
    """SAC-Off-TR's final returns [seeds, initial states], seeds in the settings' order."""
    return returns_matrix(TaskFiles(root, task), settings.seeds, "sac_off_tr", "sac_off_tr")


# %% [markdown]
# ## CDPC at each α, and the paired differences

# %%
rows, references = [], []
for task in settings.tasks:
    clean, sac = condition_returns(task, zero), model_free_returns(task)
    if list(clean.index) != list(sac.index) or list(clean.columns) != list(sac.columns):  # paired row by row
        raise ValueError(f"{task}: CDPC ran {clean.shape[1]} evaluation episodes a seed, SAC-Off-TR "
                         f"{sac.shape[1]}: rerun both with the same evaluation.episodes")
    references.append({"task": task, "method": "sac_off_tr",
                       **dict(zip(("mean", "low", "high"), crossed_bootstrap(sac.to_numpy())))})
    for alpha in settings.alphas:
        noisy = condition_returns(task, alpha)
        row = {"task": task, "alpha": alpha, "seeds": len(settings.seeds), "episodes": noisy.shape[1]}
        row.update(zip(("mean", "low", "high"), crossed_bootstrap(noisy.to_numpy())))
        for name, other in (("vs_clean", clean), ("vs_sac_off_tr", sac)):
            differences = noisy.to_numpy() - other.to_numpy()
            row.update(zip((f"{name}_mean", f"{name}_low", f"{name}_high"), crossed_bootstrap(differences)))
            row[f"{name}_states_won"] = int((differences.mean(axis=0) > 0).sum())
        rows.append(row)
summary, references = pd.DataFrame(rows), pd.DataFrame(references)
display(summary.round(3))

# %% [markdown]
# ## The table and the figure

# %%
def interval(row, name: str = "") -> str:
    prefix = f"{name}_" if name else ""
    sign = "+" if name else ""
    return (f"{row[prefix + 'mean']:{sign}.2f} [{row[prefix + 'low']:{sign}.2f}, "
            f"{row[prefix + 'high']:{sign}.2f}]")


note = f"mean of {len(settings.seeds)} seed{'s' if len(settings.seeds) > 1 else ''} × {int(summary['episodes'].iloc[0])} evaluation episodes; {CROSSED_NOTE}"
table = pd.DataFrame([{"task": row["task"], "α": f"{row['alpha']:g}", "CDPC return": interval(row),
                       "CDPC(α) − CDPC(0)": interval(row, "vs_clean"),
                       "CDPC(α) − SAC-Off-TR": interval(row, "vs_sac_off_tr")} for _, row in summary.iterrows()])
sac_levels = "; ".join(f"{r.task}: {r.mean:.2f} [{r.low:.2f}, {r.high:.2f}]" for r in references.itertuples())
markdown = (table.to_markdown(index=False) + f"\n\nSAC-Off-TR (true reward, no model): {sac_levels}. "
            f"Planner: {settings.planner}. {note[0].upper() + note[1:]}.\n")
display(Markdown(markdown))

# %%
for task in settings.tasks:
    fig = plots.plot_model_noise(summary[summary["task"] == task], references[references["task"] == task],
                                 "CDPC through a noisy dynamics model (Table 3)", note)
    files.outputs.figure(task).parent.mkdir(parents=True, exist_ok=True)
    plots.show(fig, files.outputs.figure(task))

# %%
write_text(files.outputs.figure(settings.tasks[0]).parent / "table3.md", markdown)
write_text(files.outputs.summary(".csv"), summary.to_csv(index=False))
write_json(files.outputs.summary(".json"), {
    **{key: getattr(settings, key) for key in ("alphas", "planner", "tasks", "seeds")},
    "interval": note,
    "sac_off_tr": {r.task: {"mean": r.mean, "low": r.low, "high": r.high} for r in references.itertuples()},
    "conditions": {task: {f"{row.alpha:g}": {key: getattr(row, key) for key in summary.columns if key != "task"}
                          for row in summary[summary["task"] == task].itertuples()} for task in settings.tasks},
})
