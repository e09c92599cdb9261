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
# # The paper's claims, measured here
#
# Each empirical claim of the paper, with its own words, the comparison it implies, what this
# study measured for it and a verdict: **holds**, **does not hold**, or **not tested** (what
# would test it). A claim that fails here is a result like one that holds.
#
# The rules, fixed before reading any number:
# - *"X beats Y"* holds on a task when the paired difference X − Y over the same initial
#   states has a 95% interval above 0. Every method of a task was evaluated on the same
#   initial states and seeds, so the difference is taken per (seed, initial state); its
#   interval comes from a **crossed bootstrap** that resamples the learning seeds and the
#   initial states, both with replacement, so it covers the spread of both. A claim against
#   several methods holds when it holds against each.
# - *"X is comparable to or better than Y"* holds unless X − Y's interval lies below 0.
# - Preference accuracy is per decoder and seed (the same held-out pairs for every decoder):
#   its paired difference gets a 95% t-interval over seeds, so it needs two seeds at least.
# - The gridworld is exact where it can be (enumerating decoders) and otherwise compares
#   recovery counts over training runs with Fisher's exact test (p < 0.05).
#
# Everything is read from the metrics of the stages that ran: no model runs here.

# %% tags=["parameters"]
tasks = {"reacher-3joints": {"source": "Reacher-obsreward-v0", "target": "Reacher-3joints-v0"}}  # study.tasks
seeds = [0, 1, 2, 3, 4]

# %%
from cdpc.stage import check_inputs

check_inputs("claims")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import json

import numpy as np
import pandas as pd
from IPython.display import Markdown, display
from scipy import stats

from cdpc import config, methods, plots, results
from cdpc.io import write_json, write_text
from cdpc.paths import output_root, project_root
from cdpc.results import StageResults
from cdpc.statistics import (BOOTSTRAP_REPS, BOOTSTRAP_SEED, CROSSED_NOTE, crossed_bootstrap, curve_instability,
                             curve_speed, seed_t_interval)
from cdpc.study import TaskFiles

config.validate_study(tasks, seeds)
tasks = list(tasks)  # the task names; their envs are the pair table's (checked above)
root = project_root()
out_root = output_root(root)
plots.apply_style()

# %% [markdown]
# ## Each task's returns and accuracies, per seed and initial state
#
# (The paired statistics, `crossed_bootstrap` and `seed_t_interval`, live in `cdpc.statistics`.)

# %%
def completed_results(task: str) -> list[StageResults]:
    """The results of `task`'s method stages, one per (stage, seed), for the stages run for every seed."""
    files = TaskFiles(root, task)
    stages = [s for s in results.STAGES if all(StageResults(files, seed, s).exists() for seed in seeds)]
    return [StageResults(files, seed, s) for s in stages for seed in seeds]


def task_returns(completed: list[StageResults]) -> dict[str, np.ndarray]:
    """Every method's final true return, as [seeds, initial states]."""
    table = pd.concat([r.read_returns().assign(seed=r.seed) for r in completed])
    return {m: g.pivot(index="seed", columns="episode", values="return").loc[seeds].to_numpy()
            for m, g in table.groupby("method", sort=False)}


def task_accuracies(completed: list[StageResults]) -> dict[str, np.ndarray]:
    """Each decoder's held-out preference accuracy, one per seed (decoders found for every seed)."""
    found: dict[str, list[float]] = {}
    for r in sorted(completed, key=lambda r: seeds.index(r.seed)):  # seed order, as the returns' rows
        for m, row in r.read_metrics()["methods"].items():
            if m in methods.decoders() and "preference_accuracy" in row:
                found.setdefault(m, []).append(row["preference_accuracy"])
    return {m: np.array(v) for m, v in found.items() if len(v) == len(seeds)}


# %% [markdown]
# ## The claims
#
# Each claim: the paper's words and where they are, and the comparison (`better`: CDPC beats
# each method; `comparable`: CDPC is not below it; `accuracy`: CDPC's decoder keeps more
# held-out preferences). Then the claims this study does not measure yet, with the work that would.

# %%
PAPER_TASKS = "HalfCheetah-3legs, Walker-head, IIWA Lift / Door / NutAssemblyRound"
TASK_CLAIMS = [
    dict(id="beats_unsupervised_cdrl", where="§6.2, Fig. 5",
         paper="DCC and CMD perform relatively poorly ... they suffer from the identifiability issue",
         kind="better", others=["dcc", "cmd"]),
    dict(id="beats_offline_rl_with_reward", where="§1, §6.2, Fig. 5",
         paper="superior sample efficiency ... even when compared to the baselines with true reward information",
         kind="better", others=["sac_off_tr", "sac_off_rm"]),
    dict(id="beats_filtered_bc", where="§6.1, Fig. 5",
         paper="CDPC demonstrates greater efficiency compared to the baseline methods (%BC among them)",
         kind="better", others=["bc_top_10", "bc_top_20", "bc_top_50"]),
    dict(id="comparable_to_cat_tr", where="§6.2, Fig. 11",
         paper="comparable or better cross-domain performance than CAT-TR, which has access to the true reward",
         kind="comparable", others=["cat_tr"]),
    dict(id="decoder_beats_cdrl_decoders", where="§6.2, Fig. 6",
         paper="higher total rewards than all the other CDRL methods, even than CAT-TR with true reward signals",
         kind="better", others=["mpc_dcc", "mpc_cmd", "mpc_cat_tr"]),
    dict(id="preference_loss_matters", where="§6.2, Fig. 7",
         paper="trained with preference consistency loss yields noticeably improved results compared to ... without",
         kind="better", others=["cdpc_no_pref"]),
    dict(id="higher_preference_accuracy", where="§6.2, Fig. 8",
         paper="the CDPC decoder is significantly better in achieving preference consistency",
         kind="accuracy", others=["dcc", "cmd", "cat_tr"]),
    dict(id="naive_method_poor", where="App. B, Fig. 12",
         paper="Performance of naive method is poor and unstable",
         kind="better", others=["naive_cdpc"]),
]
NOT_TESTED = [
    dict(id="domain_similarity", where="§6.2, Fig. 11",
         paper="reliably achieve cross-domain transfer despite the slight decrease ... with the number of joints",
         needs="reacher-4/5/6joints in study.tasks (issue 14, Fig. 11)"),
    dict(id="other_families", where="abstract, §6",
         paper="effective and data-efficient knowledge transfer across domains, outperforming state-of-the-art CDRL",
         needs=f"the other tasks ({PAPER_TASKS}; issue 16)"),
    dict(id="cross_task_same_robot", where="App. F.3, Fig. 16–18",
         paper="transfer between different tasks within the same robotic environment",
         needs="halfcheetah-stand and panda-stack-pickplace (issue 16)"),
]

# %% [markdown]
# ## The gridworld: the identifiability issue and preferences (Fig. 1, App. A)

# %%
grid = json.loads((root / "metrics" / "gridworld.json").read_text())
runs = pd.read_csv(root / "metrics" / "gridworld_runs.csv")
recovered = runs.assign(true=runs["outcome"] == "true correspondence").groupby("method")["true"].agg(["sum", "count"])
(cdpc_true, cdpc_runs), (dcc_true, dcc_runs) = recovered.loc["CDPC"], recovered.loc["DCC"]
fisher_p = float(stats.fisher_exact([[cdpc_true, cdpc_runs - cdpc_true], [dcc_true, dcc_runs - dcc_true]],
                                    alternative="greater").pvalue)
gridworld_rows = [
    dict(claim="cii_exists", task="gridworld", where="§4, Fig. 1, App. A",
         paper="identifying the better decoder based only on dynamics cycle consistency loss appears infeasible",
         comparison="≥ 2 decoders of zero DCC loss with different returns, and DCC-only training lands on a wrong one",
         evidence=(f"{grid['zero_dcc_loss_decoders']} zero-loss decoders of {grid['decoders']}; "
                   f"{dcc_runs - dcc_true} of {dcc_runs} DCC-only runs end on the CII twin"),
         verdict="holds" if grid["zero_dcc_loss_decoders"] >= 2 and dcc_true < dcc_runs else "does not hold"),
    dict(claim="fig1_pair_has_zero_dcc_loss", task="gridworld", where="Fig. 1",
         paper="both ensuring transitions via π_src with zero dynamics cycle consistency loss",
         comparison="the policy form of the DCC loss (Eq. 3) is 0 for both φα and φβ",
         evidence=(f"φα {grid['policy_dcc_loss_phi_alpha']:g}, φβ {grid['policy_dcc_loss_phi_beta']:g} "
                   f"(returns {grid['return_phi_alpha']:g} and {grid['return_phi_beta']:g})"),
         verdict="holds" if grid["policy_dcc_loss_phi_alpha"] == 0 == grid["policy_dcc_loss_phi_beta"]
         else "does not hold"),
    dict(claim="preferences_resolve_cii", task="gridworld", where="abstract, §5.1",
         paper="pairwise trajectory preferences in the target domain as weak supervision",
         comparison="exactly one zero-DCC-loss decoder keeps every preference, and DCC + L_pref recovers the truth "
                    "more often than DCC alone (Fisher, p < 0.05)",
         evidence=(f"{grid['preference_consistent_among_zero_loss']} consistent among the zero-loss ones; "
                   f"recovered {cdpc_true}/{cdpc_runs} vs {dcc_true}/{dcc_runs}, p = {fisher_p:.2g}"),
         verdict="holds" if grid["preference_consistent_among_zero_loss"] == 1 and fisher_p < 0.05
         else "does not hold"),
]
display(pd.DataFrame(gridworld_rows)[["claim", "evidence", "verdict"]])

# %% [markdown]
# ## Each task: CDPC against every method, paired

# %%
def measure(claim: dict, task: str, returns: dict, accuracies: dict) -> tuple[dict, list[dict]]:
    """One claim on one task: its row of the table and its paired differences CDPC − X, one per X."""
    accuracy = claim["kind"] == "accuracy"
    values = accuracies if accuracy else returns
    pairs = []
    for other in claim["others"]:
        if "cdpc" not in values or other not in values:
            continue  # that method's stage has not run for every seed
        differences = values["cdpc"] - values[other]
        mean, low, high = seed_t_interval(differences) if accuracy else crossed_bootstrap(differences)
        states = None if accuracy else differences.shape[1]
        pairs.append(dict(claim=claim["id"], task=task, kind=claim["kind"], other=other, mean=mean, low=low,
                          high=high, passed=bool(high >= 0 if claim["kind"] == "comparable" else low > 0),
                          states=states, states_won=None if accuracy else int((differences.mean(axis=0) > 0).sum())))
    if len(pairs) < len(claim["others"]):
        verdict, evidence = "not tested", "a method's stage did not run for every seed"
    elif any(np.isnan(p["low"]) for p in pairs):
        verdict, evidence = "not tested", "one seed: no interval over seeds"
    else:
        verdict = "holds" if all(p["passed"] for p in pairs) else "does not hold"
        label = (lambda m: methods.METHODS[m].decoder) if accuracy else (lambda m: methods.METHODS[m].label)
        evidence = "; ".join(f"− {label(p['other'])}: {p['mean']:+.3g} [{p['low']:+.3g}, {p['high']:+.3g}]"
                             + (f", {p['states_won']}/{p['states']} states" if p["states"] else "") for p in pairs)
        evidence = ("accuracy CDPC " if accuracy else "return CDPC ") + evidence
    comparison = {"better": "CDPC − X > 0", "comparable": "CDPC − X not < 0",
                  "accuracy": "accuracy CDPC − X > 0"}[claim["kind"]] + " for X in " + ", ".join(claim["others"])
    return (dict(claim=claim["id"], task=task, where=claim["where"], paper=claim["paper"], comparison=comparison,
                 evidence=evidence, verdict=verdict), pairs)


task_rows, paired = [], []
for task in tasks:
    completed = completed_results(task)
    returns, accuracies = task_returns(completed), task_accuracies(completed)
    for claim in TASK_CLAIMS:
        row, pairs = measure(claim, task, returns, accuracies)
        task_rows.append(row)
        paired.extend(pairs)
paired = pd.DataFrame(paired)
display(paired.round(3))

# %% [markdown]
# ## The decoder curves (Fig. 6): faster and more stable?
#
# Each decoder's curve is the planner's validation return with each checkpoint of it, over its
# own training budget (CDPC's decoder steps, DCC's and CMD's steps, CAT-TR's PPO timesteps).
# On the common axis of the budget's share, 0 to 1 (`cdpc.statistics`), *faster* is the mean
# return over the whole budget (the area under the curve) and *more stable* is the mean
# absolute change between neighbouring tenths of the budget over its second half. The claim
# holds against a method when CDPC − X has a 95% t-interval over seeds above 0 for speed and
# below 0 for instability (one curve a seed, so the interval is over seeds).

# %%
CURVE_RIVALS = ["mpc_dcc", "mpc_cmd", "mpc_cat_tr"]
CURVE_CLAIM = dict(claim="faster_stable_decoder_curves", where="§1, Fig. 6",
                   paper="faster and more stable learning curves in training the state decoder than the other CDRL "
                         "methods")


def curve_statistics(completed: list[StageResults]) -> pd.DataFrame:
    """speed and instability of every method's decoder curve, one row per (method, seed)."""
    curves = pd.concat([r.read_curve().assign(seed=r.seed) for r in completed if r.stage in results.CURVES])
    return pd.DataFrame([{"method": method, "seed": seed,
                          "speed": curve_speed(group["iteration"], group["return_mean"]),
                          "instability": curve_instability(group["iteration"], group["return_mean"])}
                         for (method, seed), group in curves.groupby(["method", "seed"], sort=False)])


curve_rows = []
for task in tasks:
    statistics = curve_statistics(completed_results(task)).set_index(["method", "seed"])
    found = {m for m, _ in statistics.index}
    if not {"cdpc", *CURVE_RIVALS} <= found:
        curve_rows.append(dict(CURVE_CLAIM, task=task, comparison="—", verdict="not tested",
                               evidence=f"a curve of {sorted({'cdpc', *CURVE_RIVALS} - found)} did not run for every seed"))
        continue
    parts, passed = [], []
    for other in CURVE_RIVALS:
        speed = seed_t_interval((statistics.loc["cdpc", "speed"] - statistics.loc[other, "speed"]).loc[seeds].to_numpy())
        unstable = seed_t_interval((statistics.loc["cdpc", "instability"]
                                    - statistics.loc[other, "instability"]).loc[seeds].to_numpy())
        passed.append(speed[1] > 0 and unstable[2] < 0)
        parts.append(f"− {methods.METHODS[other].label}: speed {speed[0]:+.3g} [{speed[1]:+.3g}, {speed[2]:+.3g}], "
                     f"instability {unstable[0]:+.3g} [{unstable[1]:+.3g}, {unstable[2]:+.3g}]")
    verdict = "not tested" if len(seeds) < 2 else "holds" if all(passed) else "does not hold"
    curve_rows.append(dict(CURVE_CLAIM, task=task, verdict=verdict,
                           comparison="speed CDPC − X > 0 and instability CDPC − X < 0 for X in " + ", ".join(CURVE_RIVALS),
                           evidence=f"curve CDPC ({len(seeds)} seeds, validation return on the budget's share) "
                                    + "; ".join(parts)))
display(pd.DataFrame(curve_rows)[["task", "verdict", "evidence"]])

# %% [markdown]
# The paired differences of final return, as a figure: CDPC minus each method, right of 0 in
# CDPC's favour.

# %%
fig_dir = out_root / "figures" / "claims"
fig_dir.mkdir(parents=True, exist_ok=True)
for task in tasks:
    if paired.empty:  # no method stage has run for every seed yet
        break
    rows = paired[(paired["task"] == task) & (paired["kind"] != "accuracy")].drop_duplicates("other")
    if rows.empty:
        continue
    # the close calls in a zoomed panel: the naive method and DCC are tens of return points behind
    close = rows[rows["low"] < 3.0]
    pad = 0.05 * (close["high"].max() - close["low"].min()) if len(close) >= 2 else 0.0
    zoom = (min(close["low"].min(), 0.0) - pad, close["high"].max() + pad) if len(close) >= 2 else None
    fig = plots.plot_method_intervals(
        rows.rename(columns={"other": "method"}), f"{task}: CDPC minus each method, final true return",
        "CDPC − method (final return)", zoom=zoom,
        reference={"no difference": 0.0},
        note=f"mean over {len(seeds)} seeds × {int(rows['states'].iloc[0])} shared initial states; "
             f"{CROSSED_NOTE}")
    plots.show(fig, fig_dir / f"paired_differences_{task}")

# %% [markdown]
# ## A noisy dynamics model (App. F.1, Table 3)
#
# Read from stage `model_noise_table`: CDPC planning through a model whose every imagined state
# gets noise of std α × the dimension's range, paired per (seed, initial state) with SAC-Off-TR.
# The paper's claim is two-fold; its testable part decides: CDPC stays above SAC-Off-TR at
# every α (each interval above 0). What the noise costs (CDPC(α) − CDPC(0)) is in the evidence.

# %%
noise_path = root / "metrics" / "model_noise.json"
noise = json.loads(noise_path.read_text()) if noise_path.exists() else {"conditions": {}}
noise_rows = [] if noise["conditions"] else [dict(
    claim="noisy_dynamics", task="—", where="App. F.1, Table 3",
    paper="the performance of CDPC is only slightly affected ... superior to SAC-Off-TR", comparison="—",
    evidence="needs stage model_noise_table (metrics/model_noise.json)", verdict="not tested")]
for task, conditions in noise["conditions"].items():
    evidence = "; ".join(
        f"α {alpha}: {c['vs_sac_off_tr_mean']:+.3g} [{c['vs_sac_off_tr_low']:+.3g}, {c['vs_sac_off_tr_high']:+.3g}] "
        f"(vs α 0: {c['vs_clean_mean']:+.3g} [{c['vs_clean_low']:+.3g}, {c['vs_clean_high']:+.3g}])"
        for alpha, c in conditions.items())
    noise_rows.append(dict(
        claim="noisy_dynamics", task=task, where="App. F.1, Table 3",
        paper="the performance of CDPC is only slightly affected ... superior to SAC-Off-TR",
        comparison=f"CDPC(α) − SAC-Off-TR > 0 for every α in {noise['alphas']} (model noise std α × range)",
        evidence=f"return CDPC(α) − SAC-Off-TR, {len(noise['seeds'])} seeds × "
                 f"{next(iter(conditions.values()))['episodes']} states: " + evidence,
        verdict="holds" if all(c["vs_sac_off_tr_low"] > 0 for c in conditions.values()) else "does not hold"))
display(pd.DataFrame(noise_rows)[["task", "verdict", "evidence"]])

# %% [markdown]
# ## D_tar's size, expert share and label noise (Fig. 5, 9, 10)
#
# Read from stage `data_sweep_figure@<sweep>`: at each value of the sweep's key, D_tar was
# recollected and every method of the sweep retrained on it; params.yaml's own value is the main
# study's runs on the sweep's seeds. Every comparison is paired per (seed, initial state) with a
# crossed-bootstrap interval. The rules:
# - Fig. 5, *greater efficiency than the baselines across dataset sizes*: at every |D_tar|,
#   CDPC − X > 0 for every baseline X of the sweep (CAT-TR reads no D_tar: see its own row). While
#   a baseline's stages have not run at every size, the claim is not tested, unless one that ran
#   already fails it.
#
# The evidence shows beside each crossed-bootstrap interval the t-interval over the seeds' mean
# differences: with three seeds the bootstrap's seed axis is coarse, and the t-interval is the
# stricter reading (the verdict follows the crossed bootstrap, as every other row does).
# - Fig. 9, *benefits from more expert data and performs reliably with little or none*: CDPC at
#   the highest α minus CDPC at the lowest > 0, and at every α up to 0.1 CDPC − untrained decoder > 0
#   (the trained decoder still helps).
# - Fig. 10, *still learns successfully with some labels scrambled*: at every β in (0, 0.2],
#   CDPC − untrained decoder > 0.

# %%
DATA_CLAIMS = {
    "data.transitions": dict(claim="dataset_size", where="Fig. 5, Fig. 16",
                             paper="greater efficiency compared to the baseline methods across various dataset sizes"),
    "data.expert_ratio": dict(claim="expert_share", where="§6.2, Fig. 9",
                              paper="CDPC can benefit from a higher proportion of expert data and perform reliably "
                                    "with limited or no expert data"),
    "preferences.flip_ratio": dict(claim="flipped_labels", where="§6.2, Fig. 10",
                                   paper="CDPC still can learn successfully when only a certain proportion of the "
                                         "preference labels are scrambled"),
}
# what CDPC is paired with at each value besides the baselines: its references and itself at other values
NOT_BASELINES = ("untrained_decoder", "bc", "expert", "random", "zero_action", "cdpc_at_main_value",
                 "cdpc_at_lowest_value")


def interval_text(d: dict) -> str:
    """The crossed-bootstrap interval, and the coarser t-interval over the seeds' means beside it."""
    return (f"{d['mean']:+.3g} [{d['low']:+.3g}, {d['high']:+.3g}] "
            f"(seeds' t: [{d['seed_t_low']:+.3g}, {d['seed_t_high']:+.3g}])")


def data_claim(sweep: dict, task: str) -> dict:
    """One data sweep's claim on one task, from its figure's paired differences CDPC − X at each value."""
    claim, values, key = DATA_CLAIMS[sweep["key"]], sweep["values"], sweep["key"]
    gaps = {float(value): by_method for value, by_method in sweep["cdpc_minus"][task].items()}
    if key == "data.transitions":
        tests = {f"|D_tar| {v:g}: − {methods.METHODS[x].label}": d for v in values for x, d in gaps[v].items()
                 if x not in NOT_BASELINES}
        shown = {}  # many tests: the evidence shows each size's closest one (and every failure)
        for v in values:
            at_size = {name: d for name, d in tests.items() if name.startswith(f"|D_tar| {v:g}:")}
            closest = min(at_size, key=lambda name: at_size[name]["low"])
            shown[closest] = at_size[closest]
    elif key == "data.expert_ratio":
        tests = {f"CDPC(α {values[-1]:g}) − CDPC(α {values[0]:g})": gaps[values[-1]]["cdpc_at_lowest_value"],
                 **{f"α {v:g}: − untrained decoder": gaps[v]["untrained_decoder"] for v in values if v <= 0.1}}
        shown = tests
    else:
        tests = {f"β {v:g}: − untrained decoder": gaps[v]["untrained_decoder"] for v in values if 0 < v <= 0.2}
        shown = tests
    failed = [name for name, d in tests.items() if not d["low"] > 0]
    # a method stage that has not run yet leaves the claim untested, unless one that ran already fails it
    untested = len(sweep["seeds"]) < 2 or not tests or (sweep["not_run"] and not failed)
    verdict = "not tested" if untested else "does not hold" if failed else "holds"
    seeds = f"{len(sweep['seeds'])} seed{'s' if len(sweep['seeds']) > 1 else ''}"
    fails = f"{len(failed)} of {len(tests)} fail" + (f": {', '.join(failed)}" if len(failed) <= 4 else "")
    evidence = (f"return CDPC, {seeds} × {sweep['episodes']} states: "
                + "; ".join(f"{name}: {interval_text(d)}" for name, d in shown.items())
                + (f" ({fails})" if failed and verdict != "not tested" else "")
                + (f"; not run yet: {', '.join(sweep['not_run'])}" if sweep["not_run"] else ""))
    return dict(claim=claim["claim"], task=task, where=claim["where"], paper=claim["paper"],
                comparison="each of: " + ", ".join(tests) + " > 0", evidence=evidence, verdict=verdict)


sweep_files = (root / "metrics" / "data_sweeps").glob("*.json")
data_sweeps = sorted((json.loads(path.read_text()) for path in sweep_files),  # in DATA_CLAIMS' order
                     key=lambda sweep: list(DATA_CLAIMS).index(sweep["key"]) if sweep["key"] in DATA_CLAIMS else 0)
data_rows = [data_claim(sweep, task) for sweep in data_sweeps if sweep["key"] in DATA_CLAIMS
             for task in sweep["cdpc_minus"] if task in tasks]
found = {sweep["key"] for sweep in data_sweeps}
data_rows += [dict(claim=c["claim"], task="—", where=c["where"], paper=c["paper"], comparison="—",
                   evidence=f"needs metrics/data_sweeps/<sweep>.json of a data sweep of {key} (stage data_sweep_figure)",
                   verdict="not tested") for key, c in DATA_CLAIMS.items() if key not in found]
display(pd.DataFrame(data_rows)[["claim", "task", "verdict", "evidence"]])

# %% [markdown]
# ## The table

# %%
untested = [dict(claim=c["id"], task="—", where=c["where"], paper=c["paper"], comparison="—",
                 evidence=f"needs {c['needs']}", verdict="not tested") for c in NOT_TESTED]
table = pd.DataFrame(gridworld_rows + task_rows + curve_rows + noise_rows + data_rows + untested)[
    ["claim", "task", "where", "paper", "comparison", "evidence", "verdict"]]
# the readable table (README, figures/claims/claims.md); claims.csv keeps every column
markdown = table[["claim", "task", "where", "verdict", "evidence"]].to_markdown(index=False)
display(Markdown(markdown))
counts = table["verdict"].value_counts().to_dict()
print(counts)

# %%
metrics_dir = out_root / "metrics"
metrics_dir.mkdir(parents=True, exist_ok=True)
write_text(metrics_dir / "claims.csv", table.to_csv(index=False))
write_text(fig_dir / "claims.md", markdown + "\n")
write_json(metrics_dir / "claims.json", {
    "tasks": tasks, "seeds": seeds, "bootstrap": {"reps": BOOTSTRAP_REPS, "seed": BOOTSTRAP_SEED},
    "verdict_counts": {v: int(counts.get(v, 0)) for v in ("holds", "does not hold", "not tested")},
    "verdicts": {f"{row.claim}@{row.task}": row.verdict for row in table.itertuples()},
    "paired_differences": {f"{row.claim}@{row.task}:{row.other}": {"mean": row.mean, "low": row.low, "high": row.high}
                           for row in paired.itertuples()},
})
