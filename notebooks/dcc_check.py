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
# # Do DCC and CMD fail for a bug? A target without CII: the source with permuted coordinates
#
# On reacher-3joints DCC and CMD learn correspondences that do not transfer (stages `dcc`,
# `cmd`). The paper blames the correspondence identifiability issue; it could also be a bug.
# Here the target is the source env itself (Reacher, 2 joints) with its observation and
# action coordinates permuted, so the correct correspondence is known exactly — up to
# Reacher's own symmetries (a mirror, and turning the scene about the base), which keep
# dynamics and reward and are allowed for.
#
# 1. DCC and CMD from a random start, with the weights of params `dcc` / `cmd`;
# 2. the objective at the truth (the known permutations themselves) against the learned maps';
# 3. DCC started from a *wrong* correspondence near the truth (three pairs of coordinates
#    swapped): does its objective pull it back?
#
# Error: per source coordinate, MSE / variance of G(permuted s) against s (0: exact, ~1: no
# better than the mean), under the best of the truth and its symmetric twins.

# %% tags=["parameters"]
dcc_check = {"seed": 0, "transitions": 20000, "expert_ratio": 0.2, "source_model_iterations": 3000,
             "dcc_steps_per_round": 2000, "cmd_steps": 12000, "repair_steps": 4000, "eval_episodes": 10}
dcc = {"source_model_iterations": 5000, "rounds": 3, "steps_per_round": 7000, "batch_size": 32, "lr": 0.0001,
       "adversarial_weight": 10.0, "dynamics_weight": 100.0, "action_cycle_weight": 30.0, "checkpoint_every": 3500,
       "hidden": [64, 256], "action_hidden": [64, 256], "discriminator_hidden": [64, 64]}
cmd = {"source_model_iterations": 5000, "steps": 42000, "batch_size": 32, "lr": 0.0001, "adversarial_weight": 10.0,
       "dynamics_weight": 100.0, "action_cycle_weight": 30.0, "checkpoint_every": 3500, "hidden": [64, 256],
       "action_hidden": [64, 256], "discriminator_hidden": [64, 64]}

# %%
from cdpc.stage import check_inputs

check_inputs("dcc_check")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import dataclasses

import pandas as pd
from IPython.display import display

from cdpc import config, experts, plots
from cdpc.baselines.permuted import PermutedCheck, reacher_symmetries
from cdpc.envs.pairs import ENV_IDS
from cdpc.io import write_json
from cdpc.paths import output_root, project_root
from cdpc.threads import torch_threads

check = config.validate_section("dcc_check", dcc_check)
dcc_params = config.validate_section("dcc", dcc)
cmd_params = config.validate_section("cmd", cmd)
SOURCE = "Reacher-obsreward-v0"  # the symmetries below are Reacher's
root = project_root()
out_root = output_root(root)  # where results go: scratch/ unless a pipeline stage runs this
out = out_root / "data" / "dcc_check"
figures = out_root / "figures" / "dcc_check"
figures.mkdir(parents=True, exist_ok=True)
plots.apply_style()


# the weights and networks of params dcc / cmd, the steps of dcc_check (F_src is the check's own)
dcc_settings = dataclasses.replace(dcc_params, steps_per_round=check.dcc_steps_per_round,
                                   checkpoint_every=check.dcc_steps_per_round)
cmd_settings = dataclasses.replace(cmd_params, steps=check.cmd_steps, checkpoint_every=check.cmd_steps)
repair_settings = dataclasses.replace(dcc_settings, rounds=1, steps_per_round=check.repair_steps // 2,
                                      checkpoint_every=check.repair_steps // 2)

# %% [markdown]
# ## The data: two source datasets, one seen through random permutations; F_src

# %%
with torch_threads(1):
    permuted = PermutedCheck(ENV_IDS[SOURCE], experts.load_expert(root / "data" / "experts" / SOURCE / "expert.zip",
                                                                    device="cpu"),
                             transitions=check.transitions, expert_ratio=check.expert_ratio, seed=check.seed,
                             source_model_iterations=check.source_model_iterations,
                             eval_episodes=check.eval_episodes, symmetries=reacher_symmetries(2))
print("observation permutation", permuted.obs_permutation, "action permutation", permuted.action_permutation)
print(f"source expert: {permuted.expert_return:.2f}")

# %% [markdown]
# ## 1. DCC and CMD from a random start

# %%
runs, objectives = {}, {}
with torch_threads(1):
    for name, settings in (("DCC", dcc_settings), ("CMD", cmd_settings)):
        result = permuted.train(settings, out / name.lower())
        runs[name] = permuted.measure(result.state_map, result.target_action_map)
        objectives[name] = permuted.objective(result)  # a CorrespondenceResult has the maps' fields

# %% [markdown]
# ## 2. The truth, and 3. DCC started from a wrong correspondence near it

# %%
hidden, action_hidden = dcc_settings.hidden, dcc_settings.action_hidden
SWAPS = [(0, 2), (6, 7), (8, 9)]  # cos q1 <-> sin q1, the two joint velocities, fingertip-target x <-> y
with torch_threads(1):
    truth = permuted.exact_maps()
    runs["truth"], objectives["truth"] = permuted.measure(truth.state_map, truth.target_action_map), \
        permuted.objective(truth)
    swapped = permuted.truth_maps(hidden, action_hidden, swapped_pairs=SWAPS)
    runs["swapped start"] = permuted.measure(swapped.state_map, swapped.target_action_map)
    objectives["swapped start"] = permuted.objective(swapped)
    repaired = permuted.train(repair_settings, out / "repair", initial_maps=swapped)
    runs["DCC from the swapped start"] = permuted.measure(repaired.state_map, repaired.target_action_map)
    objectives["DCC from the swapped start"] = permuted.objective(repaired)

table = pd.DataFrame({name: {"correspondence error": r["correspondence_error"], "mapped return": r["mapped_return"],
                             **objectives[name]} for name, r in runs.items()}).T
display(table.round(4))

# %%
errors = pd.DataFrame([{"run": name, "coordinate": i, "error": e} for name, r in runs.items()
                       for i, e in enumerate(r["per_coordinate_error"])])
COORDINATES = ["cos q1", "cos q2", "sin q1", "sin q2", "target x", "target y", "dq1", "dq2", "tip-target x",
               "tip-target y"]
fig = plots.plot_coordinate_errors(errors, COORDINATES, f"{SOURCE} with permuted coordinates: error of G per "
                                   f"coordinate, up to Reacher's symmetries\n(seed {check.seed}; returns of π_src "
                                   f"through each run's maps; expert {permuted.expert_return:.1f})",
                                   {n: r["mapped_return"] for n, r in runs.items()})
plots.show(fig, figures / "coordinate_errors")

# %%
checks = {
    "truth_has_lower_dynamics_cycle_than_dcc": objectives["truth"]["dynamics_cycle"] < objectives["DCC"]["dynamics_cycle"],
    "truth_has_lower_dynamics_cycle_than_cmd": objectives["truth"]["dynamics_cycle"] < objectives["CMD"]["dynamics_cycle"],
    "dcc_repairs_the_swapped_start": runs["DCC from the swapped start"]["correspondence_error"]
    < 0.25 * runs["swapped start"]["correspondence_error"],
    "dcc_from_random_start_recovers": runs["DCC"]["correspondence_error"] < 0.1,
}
write_json(out_root / "metrics" / "dcc_check.json", {
    "source": SOURCE, "seed": check.seed, "obs_permutation": permuted.obs_permutation.tolist(),
    "action_permutation": permuted.action_permutation.tolist(), "expert_return": permuted.expert_return,
    "swapped_pairs": SWAPS, "runs": {name: {**r, **objectives[name]} for name, r in runs.items()}, "checks": checks,
})
checks
