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
# # The correspondence identifiability issue (paper Fig. 1 and Appendix A)
#
# Cross-domain RL transfers a policy trained in a **source** domain to a **target** domain
# whose states look different. Methods such as DCC learn a *state decoder* φ⁻¹ that maps
# every target state to a source state, with no target reward at all: the decoder is good
# if the dynamics agree, i.e. stepping the source from φ⁻¹(s) lands where φ⁻¹(s′) says
# the target went. This is the **dynamics-cycle-consistency (DCC) loss**.
#
# The paper's point: dynamics can agree under more than one decoder, and those decoders
# can disagree about which behaviour is good. Then the unsupervised problem has no unique
# answer — the *correspondence identifiability issue* (CII). CDPC adds a handful of
# **preferences** between target trajectories (τᵢ ≻ τⱼ) and asks the decoder to keep
# their order when the decoded trajectories are scored by the source reward (Eq. 2).
#
# This notebook shows all of it on the paper's 3×3 gridworld, exactly (every one of the
# 9! = 362,880 decoders) and by learning (soft tabular decoders by gradient descent).

# %% tags=["parameters"]
seed = 0
trajectories = "self_avoiding"
n_random_trajectories = 40
random_horizon = 8
n_inits = 50
steps = 2000
lr = 0.05
init_scale = 1.0
dcc_weight = 10.0
marginal_weight = 10.0
entropy_start = 30.0
anneal_fraction = 0.7

# %%
import numpy as np
import pandas as pd
from IPython.display import display

from cdpc import config, gridworld, plots
from cdpc.io import write_json, write_text
from cdpc.paths import project_root

params = config.validate_section("gridworld", dict(
    seed=seed, trajectories=trajectories, n_random_trajectories=n_random_trajectories,
    random_horizon=random_horizon, n_inits=n_inits, steps=steps, lr=lr, init_scale=init_scale,
    dcc_weight=dcc_weight, marginal_weight=marginal_weight, entropy_start=entropy_start,
    anneal_fraction=anneal_fraction,
))
root = project_root()
figures = root / "figures" / "gridworld"
figures.mkdir(parents=True, exist_ok=True)
plots.apply_style()
world = gridworld.GridWorld(size=3)

# %% [markdown]
# ## The two domains
#
# Both domains are the same grid with the same rewards: start top-left, treasure (+0.5,
# collected once) bottom-left, goal (+1, ends the episode) bottom-right. The source writes
# a cell in decimal, the target in binary. The true correspondence is therefore "read the
# binary as decimal" — but a learner is not told that.

# %%
print("target", [world.binary_label(s) for s in range(world.n_states)])
print("source", [world.decimal_label(s) for s in range(world.n_states)])

# %% [markdown]
# ## The paper's example: one trajectory, two decoders
#
# τ goes right along the top row and down the right column: return 1 in the target.
# φ_α is the true correspondence; φ_β reads (row, col) as (col, row) — the mirror image of
# the grid through its diagonal, which maps the top-right corner onto the treasure. The
# grid's moves look the same under both, so both have zero DCC loss with a suitable action
# map (φ_β swaps up↔left and down↔right). Decoded, τ collects the treasure under φ_β:
# the decoder "believes" a mediocre trajectory is the best one.

# %%
tau = gridworld.paper_trajectory(world)
phi_alpha, phi_beta = world.true_decoder, world.transpose_decoder
return_alpha = float(world.returns(phi_alpha[tau]))
return_beta = float(world.returns(phi_beta[tau]))
fig = plots.plot_cii_example(world, tau, [("φ_α", phi_alpha[tau], return_alpha), ("φ_β", phi_beta[tau], return_beta)])
plots.save(fig, figures / "fig1_cii_example")
print(f"return of φ_α(τ) = {return_alpha}, of φ_β(τ) = {return_beta}")

# %% [markdown]
# **The policy form of the loss (Eq. 3).** The paper writes the DCC loss with the source
# policy's action, a ∼ π_src(φ⁻¹(s)). Take a genuinely optimal source policy (shortest path
# via the treasure to the goal; ties split evenly). Then φ_β's decoding of τ *is* the
# optimal source behaviour and scores zero, while the true correspondence φ_α does not:
# this form of the loss does not merely fail to separate the two, it prefers the wrong
# one whenever the target data are not themselves optimal.

# %%
policy = gridworld.optimal_source_policy(world)
policy_loss_alpha = gridworld.policy_dcc_loss(world, phi_alpha, tau, policy)
policy_loss_beta = gridworld.policy_dcc_loss(world, phi_beta, tau, policy)
print(f"Eq. 3 on τ with an optimal π_src: φ_α {policy_loss_alpha:g}, φ_β {policy_loss_beta:g}")

# %% [markdown]
# ## Every decoder, exactly
#
# For each of the 9! bijections from target to source states, take the best of the 4!
# action bijections ψ and compute the DCC loss
# Σ_{s,a} ‖T_src(φ⁻¹(s), ψ(a)) − φ⁻¹(T_tar(s, a))‖² (squared distance between cells).

# %%
enumeration = gridworld.enumerate_decoders(world)
zero_loss = enumeration.decoders[enumeration.zero_loss]
display(pd.DataFrame({
    "decoder (source cell of each target cell)": [" ".join(world.decimal_label(x) for x in d) for d in zero_loss],
    "action map ψ": [", ".join(f"{a}→{gridworld.ACTIONS[b]}" for a, b in zip(gridworld.ACTIONS, m))
                     for m in enumeration.action_maps[enumeration.zero_loss]],
    "kind": [gridworld.classify_decoder(world, d) for d in zero_loss],
}))

# %% [markdown]
# ## Preferences break the tie
#
# A scripted teacher ranks pairs of target trajectories by their true target return (the
# only place the target reward is read). A decoder is *preference consistent* if every
# labelled pair keeps its order when both trajectories are decoded and scored with the
# source reward — what minimising Eq. 2 asks.

# %%
rng = np.random.default_rng(params.seed)
if params.trajectories == "self_avoiding":
    labelled = gridworld.self_avoiding_paths(world)
else:
    labelled = gridworld.random_walks(world, params.n_random_trajectories, params.random_horizon, rng)
pairs = gridworld.label_pairs(world, labelled)
consistent_zero_loss = gridworld.preference_consistent(world, zero_loss, labelled, pairs)
consistent_all = gridworld.preference_consistent(world, enumeration.decoders, labelled, pairs)
print(f"{len(labelled)} target trajectories, {len(pairs)} labelled pairs")
print(f"zero-loss decoders that are preference consistent: {consistent_zero_loss.sum()} of {len(zero_loss)}")
print(f"all decoders that are preference consistent: {consistent_all.sum():,} — preferences alone do not suffice either")
fig = plots.plot_dcc_enumeration(enumeration.losses, len(zero_loss), int(consistent_zero_loss.sum()), int(consistent_all.sum()))
plots.save(fig, figures / "dcc_enumeration")

# %% [markdown]
# ## Learning the decoder by gradient descent
#
# The same question with learning instead of enumeration: a soft tabular decoder (for each
# target state a softmax over source states) and a soft action map, trained from many random
# initialisations (a) with the DCC loss alone and (b) with DCC + the preference loss of
# Eq. 2 (CDPC). A marginal-matching term stands in for DCC's adversarial loss (without it,
# mapping everything to the absorbing goal is a trivial zero), and an annealed entropy bonus
# keeps gradient descent out of poor local minima. We count how often the argmax decoder is
# the true correspondence.

# %%
train_args = dict(
    n_inits=params.n_inits, steps=params.steps, lr=params.lr, init_scale=params.init_scale,
    dcc_weight=params.dcc_weight, marginal_weight=params.marginal_weight,
    entropy_start=params.entropy_start, anneal_fraction=params.anneal_fraction,
    seed=params.seed, progress=True,
)
runs, curves = [], {}
for method, use_preferences in [("DCC", False), ("CDPC", True)]:
    learned = gridworld.train_tabular_decoders(world, labelled, pairs, use_preferences=use_preferences, **train_args)
    curves[method] = np.median(learned.loss_history, axis=1)
    for run, decoder in enumerate(learned.hard_decoders):
        runs.append({"method": method, "run": run, "outcome": gridworld.classify_decoder(world, decoder),
                     "final_dcc_loss": float(learned.final_dcc_loss[run])})
runs = pd.DataFrame(runs)
recovery = runs.assign(true=runs.outcome == "true correspondence").groupby("method")["true"].mean()
display(pd.crosstab(runs.method, runs.outcome))
fig = plots.plot_recovery(runs)
plots.save(fig, figures / "learned_recovery")

# %% [markdown]
# ## Metrics
#
# Written to `metrics/gridworld.json` (DVC metrics), the per-run outcomes to
# `metrics/gridworld_runs.csv` (from which `plots.plot_recovery` redraws the last figure),
# and the median training loss per step to `metrics/gridworld_training.csv` (`dvc plots show`).

# %%
metrics = {
    "zero_dcc_loss_decoders": int(len(zero_loss)),
    "preference_consistent_among_zero_loss": int(consistent_zero_loss.sum()),
    "preference_consistent_decoders": int(consistent_all.sum()),
    "decoders": int(len(enumeration.decoders)),
    "labelled_pairs": int(len(pairs)),
    "trajectories": int(len(labelled)),
    "recovery_rate_dcc": float(recovery["DCC"]),
    "recovery_rate_cdpc": float(recovery["CDPC"]),
    "cii_twin_rate_dcc": float((runs[runs.method == "DCC"].outcome == "CII twin (transpose)").mean()),
    "return_phi_alpha": return_alpha,
    "return_phi_beta": return_beta,
    "policy_dcc_loss_phi_alpha": float(policy_loss_alpha),
    "policy_dcc_loss_phi_beta": float(policy_loss_beta),
    "seed": params.seed,
}
(root / "metrics").mkdir(exist_ok=True)
write_json(root / "metrics" / "gridworld.json", metrics)
write_text(root / "metrics" / "gridworld_runs.csv", runs.to_csv(index=False))
training = pd.DataFrame({"step": np.arange(params.steps), **{m: c for m, c in curves.items()}})
write_text(root / "metrics" / "gridworld_training.csv", training.to_csv(index=False, float_format="%.6g"))
metrics

# %% [markdown]
# ## What to take away
#
# * Dynamics alone leave two decoders standing, and they disagree about which target
#   behaviour is good: a learner that only aligns dynamics ends up with the wrong one about
#   half the time.
# * A few preferences over target trajectories, checked through the *source* reward, keep
#   exactly the true correspondence — the idea behind CDPC.
# * Preferences alone are not enough either (tens of thousands of decoders keep every
#   labelled order): CDPC needs both terms of Eq. 5.
