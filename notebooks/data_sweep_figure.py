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
# # A data sweep: every method against one property of D_tar (Fig. 5, 9, 10)
#
# A data sweep (params `data_sweeps.<sweep>`) recollects D_tar with one key changed: its size
# |D_tar| (Fig. 5), the share α of expert trajectories (Fig. 9) or the share β of flipped
# preference labels (Fig. 10). At each value, its own stages retrain the models, the CDPC
# decoder and the sweep's baselines on that D_tar (stages `<sweep>_<stage>@…`); params.yaml's
# own value is the main study's runs. Nothing is trained here: this notebook reads their results.
#
# Beside CDPC − X for every method X at each value, `cdpc_at_main_value` and `cdpc_at_lowest_value`
# are CDPC at the value minus CDPC at params.yaml's value and at the lowest value: what the value
# does to CDPC itself.
#
# Every run of every value plays the same evaluation episodes (the initial states depend on
# neither D_tar nor the method) with the same learning seeds, so each comparison is paired per
# (seed, initial state), and each interval is a 95% crossed bootstrap over both (`cdpc.statistics`).
# CAT-TR learns online with the true reward and never reads D_tar: its main-study runs are one
# level for every value.

# %% tags=["parameters"]
sweep = "target_size"
data_sweeps = {
    "target_size": {"key": "data.transitions", "values": [10000, 25000, 200000],
                    "methods": ["evaluate", "baselines", "sac_off_tr", "dcc", "cmd"], "tasks": ["reacher-3joints"],
                    "seeds": [0, 1, 2]},
    "expert_share": {"key": "data.expert_ratio", "values": [0.0, 0.1, 0.5], "methods": ["evaluate"],
                     "tasks": ["reacher-3joints"], "seeds": [0, 1, 2]},
    "label_flips": {"key": "preferences.flip_ratio", "values": [0.1, 0.2, 0.5], "methods": ["evaluate"],
                    "tasks": ["reacher-3joints"], "seeds": [0, 1, 2]},
}
transitions = 50000   # params.yaml's value of each key a data sweep may vary (cdpc.config.DATA_SWEEP_KEYS):
expert_ratio = 0.2    # the main study's runs
flip_ratio = 0.0
n_pairs = 2000

# %%
from cdpc.stage import check_inputs

check_inputs("data_sweep_figure", sweep)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd
from IPython.display import display

from cdpc import config, methods, plots
from cdpc.io import write_json, write_text
from cdpc.paths import project_root
from cdpc.results import StageResults, returns_matrix
from cdpc.statistics import CROSSED_NOTE, crossed_bootstrap, seed_t_interval
from cdpc.study import DataSweepFiles, TaskFiles

sweeps = config.validate_section("data_sweeps", data_sweeps)
if sweep not in sweeps:
    raise config.ParamsError(f"sweep = {sweep!r} is not allowed: expected one of {', '.join(sweeps)}")
settings = sweeps[sweep]
config.validate_study(settings.tasks, settings.seeds)
main_values = config.validate_parts(data={"transitions": transitions, "expert_ratio": expert_ratio},
                                     preferences={"flip_ratio": flip_ratio, "n_pairs": n_pairs})
section, key = settings.key.split(".")
current = getattr(getattr(main_values, section), key)
values = sorted([*settings.values, current])
root = project_root()
files = DataSweepFiles(root, sweep)
plots.apply_style()
KEY_LABELS = {"data.transitions": ("|D_tar|", "|D_tar| (transitions)"),  # key: (its name, its axis)
              "data.expert_ratio": ("α", "α: share of expert trajectories in D_tar"),
              "preferences.flip_ratio": ("β", "β: share of flipped preference labels"),
              "preferences.n_pairs": ("labelled pairs", "labelled training pairs of D_tar trajectories")}


def task_files(task: str, value) -> TaskFiles:
    """The runs at `value`: the main study's at params.yaml's own, else the condition's."""
    return TaskFiles(root, task, None if value == current else files.condition(value))


# A sweep's method stages that have not run at every value and seed yet (DCC and CMD take the
# longest) are left out and named under the figure; evaluate (CDPC) must have run.
ran = [stage for stage in settings.methods
       if all(StageResults(task_files(task, value), seed, stage).exists()
              for task in settings.tasks for value in values for seed in settings.seeds)]
not_run = [stage for stage in settings.methods if stage not in ran]
if "evaluate" in not_run:
    raise FileNotFoundError(f"data sweep {sweep}: stage evaluate has not run at every value and seed; "
                            f"`dvc repro data_sweep_figure@{sweep}` runs it")
# the methods each stage measures at every value (the CEM/MPPI planners and the no-L_pref decoder
# are the main study's alone); CDPC first, the score's anchors (random, zero action) in the metrics only
MEASURED = {name: row.stage for name, row in methods.METHODS.items()
            if row.stage in ran and name not in ("cdpc_no_pref", "cdpc_cem", "cdpc_mppi")}
# drawn: Fig. 5's methods and the references (the rest, e.g. BC-top-10% and the planner with
# DCC's decoder, are in the metrics)
DRAWN = [name for name in MEASURED if name in ("cdpc", "untrained_decoder", "bc", "expert", "bc_top_20", "sac_off_tr",
                                               "sac_off_rm", "dcc", "cmd")]
print(f"method stages at every value: {', '.join(ran)}" + (f"; not run yet: {', '.join(not_run)}" if not_run else ""))


# %% [markdown]
# ## Final returns at each value, and CDPC against each method, paired

# %%
def paired(gap) -> dict:
    """A paired difference [seeds, initial states]: its crossed bootstrap, the states it wins, and
    beside them a t-interval over the seeds' mean differences (with few seeds, the coarser check)."""
    seed_mean, seed_low, seed_high = seed_t_interval(gap.mean(axis=1))
    return {**dict(zip(("mean", "low", "high"), crossed_bootstrap(gap))), "seed_t_low": seed_low,
            "seed_t_high": seed_high, "states_won": int((gap.mean(axis=0) > 0).sum()), "states": gap.shape[1]}


rows, differences, curves, references = [], [], [], []
for task in settings.tasks:
    episodes_of = None  # every run of every value plays the same evaluation episodes: checked
    for value in values:
        at_value = task_files(task, value)
        returns = {name: returns_matrix(at_value, settings.seeds, stage, name) for name, stage in MEASURED.items()}
        for name, matrix in returns.items():
            episodes_of = list(matrix.columns) if episodes_of is None else episodes_of
            if list(matrix.columns) != episodes_of:
                raise ValueError(f"{task} at {settings.key} = {value}: {name} ran evaluation episodes "
                                 f"{list(matrix.columns)[:5]}…, not those of the others ({episodes_of[:5]}…)")
        cdpc = returns["cdpc"].to_numpy()
        for name, matrix in returns.items():
            rows.append({"task": task, "value": value, "method": name, "seeds": matrix.shape[0],
                         "episodes": matrix.shape[1], **dict(zip(("mean", "low", "high"),
                                                                 crossed_bootstrap(matrix.to_numpy())))})
            if name != "cdpc":
                differences.append({"task": task, "value": value, "method": name,
                                    **paired(cdpc - matrix.to_numpy())})
        # what the value changes in CDPC itself: against the main study's runs, and the lowest value's
        for name, base in (("cdpc_at_main_value", current), ("cdpc_at_lowest_value", values[0])):
            if value != base:
                base_cdpc = returns_matrix(task_files(task, base), settings.seeds, "evaluate", "cdpc").to_numpy()
                differences.append({"task": task, "value": value, "method": name, **paired(cdpc - base_cdpc)})
        curve = pd.concat([StageResults(at_value, seed, "evaluate").read_curve() for seed in settings.seeds])
        curve = curve[curve["method"] == "cdpc"].groupby("iteration", as_index=False)["return_mean"].mean()
        curves.append(curve.assign(task=task, value=value))
    if all(StageResults(TaskFiles(root, task), seed, "cat_tr").exists() for seed in settings.seeds):
        matrix = returns_matrix(TaskFiles(root, task), settings.seeds, "cat_tr", "cat_tr").to_numpy()
        references.append({"task": task, "method": "cat_tr", **dict(zip(("mean", "low", "high"),
                                                                        crossed_bootstrap(matrix)))})
summary, differences = pd.DataFrame(rows), pd.DataFrame(differences)
curves = pd.concat(curves, ignore_index=True)
references = pd.DataFrame(references, columns=["task", "method", "mean", "low", "high"])
display(summary.pivot_table(index="method", columns="value", values="mean", sort=False).round(2))
display(differences.round(2))

# %% [markdown]
# ## The figure, per task

# %%
episodes = int(summary["episodes"].iloc[0])
seeds_text = f"{len(settings.seeds)} seed{'s' if len(settings.seeds) > 1 else ''}"
note = (f"mean of {seeds_text} × {episodes} evaluation episodes; band: {CROSSED_NOTE}"
        + (f"\nnot run yet at every value: {', '.join(not_run)}" if not_run else ""))
curve_note = f"validation episodes, mean of {seeds_text}"
for task in settings.tasks:
    drawn = summary[(summary["task"] == task) & summary["method"].isin(DRAWN)]  # in MEASURED's order
    name, axis = KEY_LABELS[settings.key]
    fig = plots.plot_data_sweep(drawn, curves[curves["task"] == task], references[references["task"] == task],
                                f"{task}: final return against {name} (data sweep {sweep})", axis, name, note,
                                curve_note, current)
    files.outputs.figure(task).parent.mkdir(parents=True, exist_ok=True)
    plots.show(fig, files.outputs.figure(task))

# %%
write_text(files.outputs.summary(".csv"), pd.concat([summary.assign(kind="return"),
                                                     differences.assign(kind="cdpc_minus")]).to_csv(index=False))
write_json(files.outputs.summary(".json"), {
    "sweep": sweep, "key": settings.key, "values": values, "main_value": current, "seeds": settings.seeds,
    "episodes": episodes, "interval": f"{CROSSED_NOTE}", "method_stages": ran, "not_run": not_run,
    "returns": {task: {f"{value:g}": {r.method: {"mean": r.mean, "low": r.low, "high": r.high}
                                      for r in summary[(summary.task == task) & (summary.value == value)].itertuples()}
                       for value in values} for task in settings.tasks},
    "cdpc_minus": {task: {f"{value:g}": {r.method: {"mean": r.mean, "low": r.low, "high": r.high,
                                                    "seed_t_low": r.seed_t_low, "seed_t_high": r.seed_t_high,
                                                    "states_won": r.states_won, "states": r.states}
                                         for r in differences[(differences.task == task)
                                                              & (differences.value == value)].itertuples()}
                          for value in values} for task in settings.tasks},
    "references": {task: {r.method: {"mean": r.mean, "low": r.low, "high": r.high}
                          for r in references[references.task == task].itertuples()} for task in settings.tasks},
})
