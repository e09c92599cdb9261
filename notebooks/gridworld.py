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
# # Why dynamics are not enough: the correspondence identifiability issue on a gridworld
#
# *A lesson on the paper's Fig. 1 and Appendix A (Cross-Domain Reinforcement Learning via
# Preference Consistency, CDPC).*
#
# **The problem.** Cross-domain reinforcement learning reuses what an agent knows in a
# **source** domain (a cheap simulator, with a reward and a trained policy) in a **target**
# domain whose states look different. A common recipe learns a *state decoder*
# φ⁻¹ : S_tar → S_src that translates every target state into a source state, without ever
# seeing a target reward. How can it tell a good translation from a bad one? By the
# dynamics: translate a target step, replay it in the source simulator, and check that the
# simulator goes where the translation says. That check is the **dynamics-cycle-consistency
# (DCC) loss**.
#
# **The catch.** Dynamics can agree under more than one decoder, and those decoders can
# disagree about which behaviour is good. Then "align the dynamics" has no unique answer:
# the *correspondence identifiability issue* (CII).
#
# **The fix.** CDPC asks a teacher, who sees the target reward, to label a few pairs of
# target trajectories (τ_i is better than τ_j), and asks the decoder to keep that order when
# the decoded trajectories are scored by the *source* reward.
#
# **In this notebook** you meet the two domains and the teacher's labels, write out both
# losses, replay the paper's example transition by transition, check every possible
# decoder exactly, then learn decoders by gradient descent, and finally explore decoders
# with a widget and try the exercises. Run all cells from the top; the learning section
# takes most of the time.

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
import time

import numpy as np
import pandas as pd
from IPython.display import HTML, Markdown, display

from cdpc import config, gridworld, gridworld_explorer, plots
from cdpc.io import write_json, write_text
from cdpc.paths import output_root, project_root

started = time.perf_counter()
params = config.validate_section("gridworld", dict(
    seed=seed, trajectories=trajectories, n_random_trajectories=n_random_trajectories,
    random_horizon=random_horizon, n_inits=n_inits, steps=steps, lr=lr, init_scale=init_scale,
    dcc_weight=dcc_weight, marginal_weight=marginal_weight, entropy_start=entropy_start,
    anneal_fraction=anneal_fraction,
))
root = project_root()
out_root = output_root(root)  # where results go: scratch/ unless a pipeline stage runs this
figures = out_root / "figures" / "gridworld"
figures.mkdir(parents=True, exist_ok=True)
plots.apply_style()
world = gridworld.GridWorld(size=3)

# %% [markdown]
# ## The two domains
#
# Both domains are the same grid with the same rewards and the same moves (up, down, left,
# right; a move into a wall stays put). They differ only in how a cell is *written*: the
# source in decimal (row, col), the target in binary. The table shows each cell as
# "target name ↔ source name".

# %%
display(Markdown(
    f"The grid is {world.size}×{world.size}. The agent starts top-left; the **treasure** "
    f"(+{world.treasure_reward:g}, paid once) is bottom-left; the **goal** (+{world.goal_reward:g}) "
    "is bottom-right, ends the episode and, as a state, is absorbing (every move stays there). "
    "Returns are undiscounted."
))
names = np.array([f"{world.binary_label(s)} ↔ {world.decimal_label(s)}" for s in range(world.n_states)])
display(pd.DataFrame(names.reshape(world.size, world.size),
                     index=[f"row {r}" for r in range(world.size)], columns=[f"col {c}" for c in range(world.size)]))

# %% [markdown]
# The true correspondence is "read the binary as decimal". A learner is not told that: to it
# the target's states are a handful of unfamiliar names, and a decoder is *any* assignment of
# them to the source's cells.
#
# ## The teacher's labels
#
# The teacher is the only part of the setup that reads the target reward. It takes a set of
# target trajectories and labels every pair with different returns, better one first; ties
# stay unlabelled. By default the trajectories are every path from the start to the goal
# that visits no cell twice.

# %%
rng = np.random.default_rng(params.seed)
if params.trajectories == "self_avoiding":
    labelled = gridworld.self_avoiding_paths(world)
else:
    labelled = gridworld.random_walks(world, params.n_random_trajectories, params.random_horizon, rng)
pairs = gridworld.label_pairs(world, labelled)
labelled_returns = gridworld.decoded_returns(world, world.true_decoder[None], labelled)[0]
display(Markdown(
    f"{len(labelled)} target trajectories ({params.trajectories.replace('_', '-')}), "
    f"{len(pairs)} labelled pairs. Their target returns: "
    + ", ".join(f"{n} with return {r:g}" for r, n in zip(*np.unique(labelled_returns, return_counts=True))) + "."
))

# %% [markdown]
# ## The two losses, written out
#
# **Dynamics cycle consistency.** Besides the decoder φ⁻¹, the learner picks an action map
# ψ : A_tar → A_src. For every target state s and action a, the target moves to
# s′ = T_tar(s, a). Decode both ends, replay the mapped action in the source simulator from
# the decoded state, and measure how far it lands from the decoded next state:
#
# $$
# \mathcal{L}_\text{dcc}(\phi^{-1}, \psi) \;=\; \sum_{s \in S_\text{tar}} \sum_{a \in A_\text{tar}}
# \Big\| \, T_\text{src}\big(\phi^{-1}(s),\, \psi(a)\big) \;-\; \phi^{-1}\big(T_\text{tar}(s, a)\big) \Big\|^2
# $$
#
# where ‖x − y‖² is the squared distance between two source cells (in rows and columns).
# *In words: translate each target move into the source, replay it there, and add up how far
# the simulator ends from where the translation says it should be.* Zero means every target
# move, translated, is a move the source can make. A decoder's DCC loss is this loss with its
# best action map. (The paper's Eq. 3 writes the same distance with the action drawn from
# the source policy, a ∼ π_src(φ⁻¹(s)), over the target data; we come back to that form.)
#
# **Preference consistency (the paper's Eq. 2).** For each labelled pair τ_i ≻ τ_j in the set
# 𝒫 of pairs, decode both trajectories and score them with the source reward, R_src(φ⁻¹(τ)):
#
# $$
# \mathcal{L}_\text{pref}(\phi^{-1}) \;=\; \frac{1}{|\mathcal{P}|} \sum_{(\tau_i \succ \tau_j) \in \mathcal{P}}
# \log\Big( 1 + e^{\,R_\text{src}(\phi^{-1}(\tau_j)) \,-\, R_\text{src}(\phi^{-1}(\tau_i))} \Big)
# $$
#
# *In words: after translation, the trajectory the teacher preferred should still score
# higher, now by the source's reward.* Each pair costs much when its order is reversed,
# log 2 when it is tied, and little (never zero) when it is kept by a wide margin. It is the
# Bradley–Terry model of preference learning: the negative log-likelihood of the teacher's
# labels if P(τ_i ≻ τ_j) = σ(R_src(φ⁻¹(τ_i)) − R_src(φ⁻¹(τ_j))).
#
# **CDPC's objective (Eq. 5)** adds them up: L_total = L_pref + β₁ L_dcc + β₂ L_rec. The
# reconstruction term L_rec (Eq. 4) keeps the decoder invertible; a decoder that is a
# permutation of the cells is invertible already, so this notebook leaves it out.

# %% [markdown]
# ## The paper's example: one trajectory, two decoders
#
# τ goes right along the top row, then down the right column to the goal. φ_α is the true
# correspondence. φ_β reads (row, col) as (col, row): the mirror image of the grid through its
# main diagonal. The mirror keeps the start and the goal where they are but swaps the
# top-right corner with the treasure.

# %%
tau = gridworld.paper_trajectory(world)
phi_alpha, phi_beta = world.true_decoder, world.transpose_decoder
return_alpha = float(world.returns(phi_alpha[tau]))
return_beta = float(world.returns(phi_beta[tau]))
fig = plots.plot_cii_example(world, tau, [("φ_α", phi_alpha[tau], return_alpha), ("φ_β", phi_beta[tau], return_beta)])
plots.show(fig, figures / "fig1_cii_example")
display(Markdown(
    f"*Figure 1. τ (target return {world.returns(tau):g}) decoded by the truth φ_α (source return "
    f"{return_alpha:g}) and by the transpose φ_β (source return {return_beta:g}): φ_β believes a "
    "trajectory that skips the treasure collects it.*"
))

# %% [markdown]
# ### The transpose's zero DCC loss, transition by transition
#
# Why do the dynamics not object to φ_β? Transposing turns rows into columns, so a target move
# down (row + 1) must become a source move right (column + 1), up becomes left, and so on;
# walls map onto walls, and the goal, on the diagonal, stays put and stays absorbing. The
# table replays τ under φ_β and its best action map ψ: each target step, its decoding, and
# where the source simulator goes from the decoded state.

# %%
beta = gridworld_explorer.make_decoding(world, "φ_β", phi_beta, labelled, pairs)
display(gridworld_explorer.transition_table(world, beta, tau))
every_transition = gridworld_explorer.transition_table(world, beta)
action_map_text = ", ".join(f"{a} → {gridworld.ACTIONS[b]}" for a, b in zip(gridworld.ACTIONS, beta.action_map))
display(Markdown(
    f"ψ maps {action_map_text}. The loss sums over *every* target (state, action), not only τ's "
    f"steps: {int(every_transition['source can make it'].sum())} of {len(every_transition)} are "
    f"consistent, so L_dcc(φ_β, ψ) = {beta.dcc_loss}. All of them, unfolded:"
))
display(HTML(f"<details><summary>every target transition under φ_β</summary>{every_transition.to_html(index=False)}</details>"))

# %% [markdown]
# ### The labelled pair the transpose gets wrong
#
# The dynamics cannot tell φ_α from φ_β; the teacher's labels can. Score each labelled pair
# after decoding with φ_β: is the teacher's order kept, tied or reversed?

# %%
beta_pairs = gridworld_explorer.pair_table(world, beta, labelled, pairs)
truth_preference_loss = gridworld.hard_preference_loss(world, phi_alpha, labelled, pairs)
verdicts = beta_pairs["verdict"].value_counts().reindex(gridworld_explorer.VERDICTS, fill_value=0)
display(Markdown(
    f"Of the {len(pairs)} labelled pairs, φ_β keeps the order of {verdicts['kept']}, ties "
    f"{verdicts['tied']} and reverses {verdicts['reversed']} (its L_pref is {beta.preference_loss:.3f}, "
    f"the truth's {truth_preference_loss:.3f})."
))
# Show the most striking mistake: a reversed pair if there is one (a tied one otherwise), the shortest.
severity = beta_pairs["verdict"].map({"reversed": 0, "tied": 1})
wrong = beta_pairs.assign(severity=severity)[severity.notna()].sort_values(["severity", "length"], kind="stable")
if len(wrong):
    worst = (int(wrong.iloc[0]["i"]), int(wrong.iloc[0]["j"]))
    display(gridworld_explorer.describe_pair(world, beta, labelled, worst))
    fig = plots.plot_decodings(world, [
        gridworld_explorer.decoding_row(world, [beta], labelled[k], f"target: {role}\ntarget return {world.returns(labelled[k]):g}")
        for role, k in zip(("τ_i (preferred)", "τ_j"), worst)
    ], title=f"a labelled pair φ_β gets wrong: {wrong.iloc[0]['verdict']}")
    plots.show(fig, figures / "transpose_wrong_pair")
    display(Markdown(
        f"*Figure 2. The teacher prefers τ_i (target return {world.returns(labelled[worst[0]]):g}) to τ_j "
        f"({world.returns(labelled[worst[1]]):g}); decoded by φ_β they score "
        f"{world.returns(phi_beta[labelled[worst[0]]]):g} and {world.returns(phi_beta[labelled[worst[1]]]):g} "
        "in the source, so L_pref penalises φ_β.*"
    ))
else:
    display(Markdown("φ_β keeps every labelled order here: these labels cannot tell it from the truth."))

# %% [markdown]
# ### The policy form of the loss (Eq. 3)
#
# The paper writes the DCC loss with the source policy's action, a ∼ π_src(φ⁻¹(s)), instead of
# a mapped target action. Take a genuinely optimal source policy (shortest path via the
# treasure to the goal; ties split evenly) and replay τ: φ_β's decoding of τ *is* the optimal
# source behaviour, the truth's is not. This form of the loss does not merely fail to separate
# the two, it prefers the wrong one whenever the target data are not themselves optimal.

# %%
policy = gridworld.optimal_source_policy(world)
policy_loss_alpha = gridworld.policy_dcc_loss(world, phi_alpha, tau, policy)
policy_loss_beta = gridworld.policy_dcc_loss(world, phi_beta, tau, policy)
display(Markdown(f"Eq. 3 on τ with an optimal π_src: φ_α {policy_loss_alpha:g}, φ_β {policy_loss_beta:g}."))

# %% [markdown]
# ## Every decoder, exactly
#
# The grid is small enough to try every decoder, each with its best action map, and compute
# its DCC loss. Which decoders fit the dynamics perfectly?

# %%
enumeration = gridworld.enumerate_decoders(world)
zero_loss = enumeration.decoders[enumeration.zero_loss]
display(Markdown(
    f"{len(enumeration.decoders):,} decoders ({world.n_states}!), each with the best of the "
    f"{len(gridworld.all_permutations(gridworld.N_ACTIONS))} action maps; {len(zero_loss)} have zero DCC loss:"
))
display(pd.DataFrame({
    "decoder (source cell of each target cell)": [" ".join(world.decimal_label(x) for x in d) for d in zero_loss],
    "action map ψ": [", ".join(f"{a}→{gridworld.ACTIONS[b]}" for a, b in zip(gridworld.ACTIONS, m))
                     for m in enumeration.action_maps[enumeration.zero_loss]],
    "kind": [gridworld.classify_decoder(world, d) for d in zero_loss],
}))

# %% [markdown]
# ## Preferences break the tie
#
# A decoder is *preference consistent* if every labelled pair keeps its order, strictly,
# when both trajectories are decoded and scored with the source reward: what minimising
# L_pref asks. Check it for the zero-loss decoders, and for all of them.

# %%
consistent_zero_loss = gridworld.preference_consistent(world, zero_loss, labelled, pairs)
consistent_all = gridworld.preference_consistent(world, enumeration.decoders, labelled, pairs)
survivors = [gridworld.classify_decoder(world, d) for d in zero_loss[consistent_zero_loss]]
fig = plots.plot_dcc_enumeration(enumeration.losses, len(zero_loss), int(consistent_zero_loss.sum()), int(consistent_all.sum()))
plots.show(fig, figures / "dcc_enumeration")
display(Markdown(
    f"*Figure 3. Left: the DCC loss of all {len(enumeration.decoders):,} decoders ({len(zero_loss)} at zero). "
    f"Right: the zero-loss decoders that keep every labelled order: {int(consistent_zero_loss.sum())} "
    f"({', '.join(survivors) or 'none'}); preferences alone accept {int(consistent_all.sum()):,} decoders.*"
))

# %% [markdown]
# ### Preferences alone are not enough
#
# Many decoders keep every labelled order. Search them for the one with the smallest DCC loss
# above zero: a decoder the teacher cannot fault, which only the dynamics rule out.

# %%
impostor = gridworld_explorer.make_decoding(
    world, "preference-consistent",
    enumeration.decoders[gridworld.preference_only_decoder(enumeration, consistent_all)], labelled, pairs,
)
impostor_transitions = gridworld_explorer.transition_table(world, impostor)
broken = impostor_transitions[~impostor_transitions["source can make it"]]
display(Markdown(
    f"It keeps the order of {impostor.pairs_kept} of {len(pairs)} pairs, with L_pref = "
    f"{impostor.preference_loss:.3f}, yet its DCC loss is {impostor.dcc_loss}: "
    f"{len(broken)} of {len(impostor_transitions)} target transitions, all starting at the target cells "
    f"{', '.join(sorted(set(broken['target s'])))}, are moves the source cannot make. It maps the target's "
    f"goal {world.binary_label(world.goal)} to the source's {world.decimal_label(impostor.decoder[world.goal])} "
    f"and the target's treasure {world.binary_label(world.treasure)} to the source's "
    f"{world.decimal_label(impostor.decoder[world.treasure])}. Its broken transitions:"
))
display(broken)

# %% [markdown]
# ## Learning the decoder by gradient descent
#
# Real decoders are learned, not enumerated. Here each learner is a *soft* tabular decoder:
# for each target state s a softmax P[s, ·] over source cells, and likewise a soft action map
# Q[a, ·]. The losses become their expectations when the maps are sampled; the soft DCC loss
# is averaged over the |S_tar|·|A_tar| transitions rather than summed, and equals
# L_dcc / (|S_tar|·|A_tar|) at a hard decoder. We train many random initialisations of
# (a) the DCC loss alone and (b) DCC plus L_pref (CDPC), and count which correspondence each
# lands on. Two helpers make gradient descent work; both objectives get them alike.
#
# **Marginal matching: why.** A soft decoder has a cheap way to make every step agree:
# translate every target state to the same source cell, the goal. The goal is absorbing, so
# the replayed step stays there, and the decoded next state is the goal too: zero DCC loss,
# and a useless decoder. DCC (Zhang et al., 2021) rules this out with an adversary that must
# not tell decoded states from real source states. Here the source's cells are all equally
# common, so the stand-in asks the decoded cells to be equally common too:
#
# $$
# \mathcal{L}_\text{marg}(P) = n \sum_{x \in S_\text{src}} \Big( \bar p(x) - \tfrac{1}{n} \Big)^2,
# \qquad \bar p(x) = \tfrac{1}{n} \sum_{s \in S_\text{tar}} P[s, x], \qquad n = |S_\text{src}|.
# $$
#
# *In words: every source cell should be used as often as any other.* It is zero for every
# permutation, so it rules out collapse and nothing else.
#
# **Entropy annealing: why.** Matching a grid to itself by gradient descent is like doing a
# jigsaw by greedy moves: from a random start the decoder commits early to a partial match,
# and from there every small change looks worse. It stalls in a poor local minimum, often a
# map that sends two target states to one cell. An entropy bonus H rewards soft, undecided
# maps; while it is large, the loss surface is smoothed and the decoder can settle the overall
# shape first. The bonus then falls linearly to zero, and the maps harden into a permutation.
# This is *deterministic annealing*, the smooth cousin of simulated annealing. What each run
# minimises at step t:
#
# $$
# \underbrace{\mathcal{L}_\text{pref}}_{\text{CDPC only}} + \beta_1\, \mathcal{L}_\text{dcc}^\text{soft}
# + \lambda\, \mathcal{L}_\text{marg} - T(t)\, \tfrac{1}{n}\big[H(P) + H(Q)\big],
# \qquad T(t) = T_0 \max\!\Big(0,\; 1 - \frac{t}{f \cdot \text{steps}}\Big).
# $$

# %%
display(Markdown(
    f"Here β₁ = {params.dcc_weight:g}, λ = {params.marginal_weight:g}, T₀ = {params.entropy_start:g} and "
    f"f = {params.anneal_fraction:g}: the bonus is gone after {params.anneal_fraction * params.steps:g} of "
    f"{params.steps} Adam steps (learning rate {params.lr:g}), from {params.n_inits} random initialisations "
    "of each objective. The loss logged below leaves the entropy bonus out."
))
train_args = dict(
    n_inits=params.n_inits, steps=params.steps, lr=params.lr, init_scale=params.init_scale,
    dcc_weight=params.dcc_weight, marginal_weight=params.marginal_weight,
    entropy_start=params.entropy_start, anneal_fraction=params.anneal_fraction,
    seed=params.seed, progress=True,
)
runs, training = [], {"step": np.arange(params.steps)}
for method, use_preferences in [("DCC", False), ("CDPC", True)]:
    learned = gridworld.train_tabular_decoders(world, labelled, pairs, use_preferences=use_preferences, **train_args)
    training[method] = np.median(learned.loss_history, axis=1)
    training[f"{method}_q25"], training[f"{method}_q75"] = np.quantile(learned.loss_history, [0.25, 0.75], axis=1)
    for run, decoder in enumerate(learned.hard_decoders):
        runs.append({"method": method, "run": run, "outcome": gridworld.classify_decoder(world, decoder),
                     "final_dcc_loss": float(learned.final_dcc_loss[run])})
runs = pd.DataFrame(runs)
training = pd.DataFrame(training)
outcomes = pd.crosstab(runs.method, runs.outcome).reindex(columns=list(plots.OUTCOME_COLORS), fill_value=0)
recovery = runs.assign(true=runs.outcome == "true correspondence").groupby("method")["true"].mean()
display(outcomes)

# %%
fig = plots.plot_recovery(runs)
plots.show(fig, figures / "learned_recovery")
runs_per_method = runs.groupby("method").size()


def outcome_text(method: str) -> str:
    """'the truth in k of n runs, its transpose twin in k′ and another map in k″' for one objective."""
    row = outcomes.loc[method]
    return (f"the truth in {row['true correspondence']} of {runs_per_method[method]} runs, the transpose in "
            f"{row['CII twin (transpose)']} and another map in {row['other']}")


display(Markdown(f"*Figure 4. Which correspondence the learned decoders (argmax) find: DCC alone found "
                 f"{outcome_text('DCC')}; CDPC found {outcome_text('CDPC')}.*"))

# %% [markdown]
# ### The training-loss curve
#
# The loss each objective minimises, over the gradient steps (the middle half of the runs
# shaded). Watch the moment the entropy bonus runs out: the maps harden, and the loss drops to
# where a permutation leaves it. DCC's loss can reach zero (at the truth or the transpose
# alike); CDPC's cannot, because Bradley–Terry charges every pair something even when its order
# is kept.

# %%
fig = plots.plot_gridworld_training(training, anneal_end=params.anneal_fraction * params.steps,
                                    at_truth={"CDPC": truth_preference_loss})
plots.show(fig, figures / "training_loss")
final = training.iloc[-1]
display(Markdown(
    f"*Figure 5. Median training loss over {params.n_inits} runs per objective; at the last step DCC's is "
    f"{final['DCC']:.3g} and CDPC's {final['CDPC']:.3g}, against the truth's L_pref of {truth_preference_loss:.3g} "
    "(dotted).*"
))

# %% [markdown]
# ## Explore it yourself
#
# Pick a decoder and a target trajectory and see the decoded path on the source grid, its
# source return and the decoder's DCC loss. The four decoders: the **truth**; the
# **transpose** (zero DCC loss, wrong about the treasure); the **preference-consistent**
# impostor found above (every labelled order kept, DCC loss above zero); and a **random**
# permutation (seeded). Red dashed arrows are decoded steps the source cannot make. The
# widget needs a running kernel; the figure after it shows its first trajectory (the paper's τ
# when it is among the labelled ones) under all four.

# %%
decodings = gridworld_explorer.explorer_decodings(world, labelled, pairs, impostor.decoder, seed=params.seed)
tau_index = next((k for k, t in enumerate(labelled) if np.array_equal(t, tau)), 0)
display(gridworld_explorer.explorer(world, decodings, labelled, pairs, trajectory=tau_index))

# %% [markdown]
# *The explorer. Left: the target trajectory (binary names); right: its decoding on the source
# grid (decimal names); the text above it gives the numbers.*

# %%
fig = gridworld_explorer.decoding_figure(world, list(decodings.values()), labelled[tau_index])
plots.show(fig, figures / "decoders_on_one_trajectory")
display(Markdown(
    f"*Figure 6. τ{tau_index} decoded by the explorer's four decoders, with each decoded path's source return "
    "and each decoder's DCC loss; red dashed: steps the source cannot make.*"
))

# %% [markdown]
# ## Metrics
#
# Written to `metrics/gridworld.json` (DVC metrics), the per-run outcomes to
# `metrics/gridworld_runs.csv` (from which `plots.plot_recovery` redraws Figure 4), and the
# training loss per step (median and quartiles over runs) to `metrics/gridworld_training.csv`
# (from which `plots.plot_gridworld_training` redraws Figure 5; `dvc plots show`).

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
    "transpose_pairs_kept": int(verdicts["kept"]),
    "transpose_pairs_tied": int(verdicts["tied"]),
    "transpose_pairs_reversed": int(verdicts["reversed"]),
    "preference_only_dcc_loss": int(impostor.dcc_loss),
    "truth_preference_loss": truth_preference_loss,
    "seed": params.seed,
}
(out_root / "metrics").mkdir(parents=True, exist_ok=True)
write_json(out_root / "metrics" / "gridworld.json", metrics)
write_text(out_root / "metrics" / "gridworld_runs.csv", runs.to_csv(index=False))
write_text(out_root / "metrics" / "gridworld_training.csv", training.to_csv(index=False, float_format="%.6g"))
print(f"computed in {time.perf_counter() - started:.0f} s")
metrics

# %% [markdown]
# ## What to take away

# %%
display(Markdown(f"""
* **Dynamics alone leave {len(zero_loss)} of {len(enumeration.decoders):,} decoders standing**, and they
  disagree about which target behaviour is good: the transpose reverses {verdicts['reversed']} and ties
  {verdicts['tied']} of the {len(pairs)} labelled pairs. A learner that only aligns dynamics ended on the
  transpose in {outcomes.loc['DCC', 'CII twin (transpose)']} of {runs_per_method['DCC']} runs
  ({metrics['cii_twin_rate_dcc']:.0%}) and on the truth in {outcomes.loc['DCC', 'true correspondence']}
  ({metrics['recovery_rate_dcc']:.0%}).
* **A few preferences, checked through the source reward, break the tie**: the zero-loss decoders that
  keep every labelled order number {int(consistent_zero_loss.sum())} ({', '.join(survivors) or 'none'}), and
  CDPC's learners found the truth in {outcomes.loc['CDPC', 'true correspondence']} of {runs_per_method['CDPC']} runs
  ({metrics['recovery_rate_cdpc']:.0%}).
* **Preferences alone are not enough**: {int(consistent_all.sum()):,} decoders keep every labelled order; the
  closest of those the dynamics reject has DCC loss {impostor.dcc_loss}. CDPC needs both terms of Eq. 5.
"""))

# %% [markdown]
# ## Exercises
#
# **1. The transpose's action map.** Without looking at the tables, work out which source
# action ψ(a) each target action must become for φ_β to have zero DCC loss. Why do the walls
# and the goal cause no trouble, and why does no other mirror or rotation of the grid survive?
#
# <details><summary>Answer</summary>
#
# Transposing swaps rows and columns, so a move that changes the row in the target changes the
# column in the source: down (row + 1) becomes right (column + 1), up becomes left, left becomes
# up and right becomes down. An edge row maps onto an edge column, so bumping into a wall maps
# onto bumping into a wall. The goal lies on the main diagonal, so φ_β maps it onto itself and
# its "every move stays here" is kept. Every other mirror or rotation of the square moves the
# bottom-right corner, so it maps the absorbing goal onto a cell the source can leave: some
# translated moves become impossible and the DCC loss is above zero. Check it with
# `gridworld_explorer.transition_table(world, beta)` and the ψ printed above.
#
# </details>
#
# **2. What does a tie cost?** Suppose the decoded returns of a labelled pair differ by d
# (preferred minus other). Write its term of L_pref for a reversal (d < 0), a tie (d = 0) and a
# kept order (d > 0). Why does CDPC's training loss (Figure 5) level off above zero?
#
# <details><summary>Answer</summary>
#
# The term is log(1 + e^(−d)). A reversal costs more than log 2, a tie exactly log 2, a kept
# order less than log 2 but never zero. On this grid the gap between a good and a poor
# trajectory is fixed by the rewards, so even the true decoder pays log(1 + e^(−d)) for every
# pair: that is the dotted line of Figure 5. Only an infinite gap would bring Bradley–Terry to
# zero, which is why the preference loss ranks decoders but has no "solved" value.
#
# </details>
#
# **3. Which labels carry information?** Would the teacher's labels still rule out the
# transpose if every labelled trajectory avoided both the treasure and the top-right corner?
# And how many of the labelled pairs would suffice?
#
# <details><summary>Answer</summary>
#
# No. Of the cells that carry reward, φ_β moves only the treasure (it swaps it with the
# top-right corner, as it swaps every cell with its mirror across the diagonal) and leaves the
# start and the goal in place, so a
# trajectory that avoids both decodes, under φ_β, to a path with the same rewards at the same
# steps as under the truth: every such pair scores alike under both decoders, and L_pref cannot
# tell them apart. (The start-to-goal paths that avoid both even have equal returns, so the
# teacher labels none of them.) Conversely one pair suffices: any pair that φ_β reverses or
# ties raises its L_pref above the truth's, as the pair table above counts. Try
# `gridworld.preference_consistent(world, zero_loss, avoiding, gridworld.label_pairs(world, avoiding))`
# with `avoiding = [t for t in labelled if not {world.treasure, world.index(0, 2)} & set(t.tolist())]`.
# Preferences help only where the candidate decoders disagree about reward.
#
# </details>
#
# **4. Preferences without dynamics.** In the explorer, pick "preference-consistent". It keeps
# every labelled order, yet its DCC loss is above zero. Find the steps the source cannot make
# (red dashed). What would go wrong if a source policy were steered through this decoder?
#
# <details><summary>Answer</summary>
#
# Its broken transitions are listed under "Preferences alone are not enough" (and drawn red
# dashed in the explorer). Each is a target move whose translation the source cannot make: the
# decoder has put some cell, often the absorbing goal, where the source's moves differ. Look at
# which target cells they start from, and where it sends the goal and the treasure (printed
# there). Its translation of *rewards* is good enough to order every labelled pair, but its
# translation of *moves* is not: a planner reasoning through it would expect moves, or an end
# of the episode, that the target does not produce, and would plan the wrong actions.
# Preferences pick among the decoders the dynamics allow; the dynamics rule out decoders that
# only flatter the teacher. That is why CDPC keeps both terms.
#
# </details>
