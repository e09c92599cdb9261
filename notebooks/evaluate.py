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
# # Cross-domain MPC in the target domain, measured by the true target reward
#
# The agent of Fig. 3: at each target state, m imagined target trajectories of h steps (the
# BC policy with exploration noise through the learned dynamics), decoded into source states
# by φ⁻¹, scored by the **source** return; the first action of the best is executed.
#
# Every method runs the same `evaluation.episodes` episodes (fresh initial states, the same
# for every method and seed); the target's true reward measures them and nothing else:
#
# | method | what it is |
# |---|---|
# | `cdpc` | the planner with the trained CDPC decoder |
# | `cdpc_no_pref` | the planner with the decoder trained without L_pref (Fig. 7) |
# | `untrained_decoder` | the planner with the decoder before training (iteration 0) |
# | `cdpc_cem`, `cdpc_mppi` | the CDPC decoder with the CEM / MPPI planners |
# | `bc` | the BC policy the planner searches around, alone |
# | `expert` | the target SAC expert (deterministic): the normalised score's 1 |
# | `random`, `zero_action` | uniform random actions (the score's 0), and the zero action |
#
# The decoder curve (Fig. 6) runs the planner with every checkpoint on *validation*
# episodes, other initial states than the evaluation's.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
condition = ""  # a data sweep's condition SWEEP/VALUE (its own D_tar, cdpc.study.TaskFiles); "": the main study
with_ablations = True  # the no-L_pref decoder and the CEM/MPPI planners (a data condition leaves them out)
gamma = 0.99
mpc = {"horizon": 20, "samples": 50, "noise_std": 0.05, "noise_on": "all", "iterations": 3, "elites": 5,
       "init_std": 0.05, "temperature": 1.0}
evaluation = {"episodes": 50, "validation_episodes": 5, "planners": ["random_shooting", "cem", "mppi"]}
max_episode_steps = 0  # data.max_episode_steps: 0 keeps the env's own episode length

# %%
from cdpc.stage import check_inputs

check_inputs("evaluate", f"{task}/{seed}", condition=condition)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd
from IPython.display import display

from cdpc import evaluate, experts, methods, plots
from cdpc.decoder_training import checkpoint_iterations, checkpoint_path
from cdpc.models import StateDecoder
from cdpc.protocol import Protocol
from cdpc.results import StageResults
from cdpc.rollouts import Stateless
from cdpc.threads import available_cores, torch_threads

protocol = Protocol.from_parameters(task, seed, condition=condition, mpc=mpc, evaluation=evaluation, gamma=gamma,
                                    max_episode_steps=max_episode_steps)
files, eval_settings = protocol.files, protocol.evaluation
plots.apply_style()

decoders = {"cdpc": StateDecoder.load(files.decoder(seed, "cdpc") / "decoder.pt"),
            **({"cdpc_no_pref": StateDecoder.load(files.decoder(seed, "no_pref") / "decoder.pt")} if with_ablations
               else {}),
            "untrained_decoder": StateDecoder.load(checkpoint_path(files.decoder(seed, "cdpc"), 0))}

# %% [markdown]
# ## Final returns of every method

# %%
policies = {name: protocol.agent(decoder) for name, decoder in decoders.items()}
for planner in eval_settings.planners if with_ablations else []:
    if planner != "random_shooting":
        policies[methods.planner_method(planner)] = protocol.agent(decoders["cdpc"], planner)
policies["bc"] = Stateless(protocol.bc.act)
policies["expert"] = experts.expert_policy(experts.load_expert(files.target_expert, device="cpu"), deterministic=True)
policies["random"] = evaluate.RandomPolicy(protocol.action_low, protocol.action_high)
policies["zero_action"] = evaluate.zero_policy(len(protocol.action_low))

with torch_threads(available_cores()):  # lockstep batches fill every core (cdpc.threads)
    returns = {name: protocol.returns(policy, name) for name, policy in policies.items()}
table = pd.DataFrame([{"method": m, "return_mean": r.mean(), "return_std": r.std()} for m, r in returns.items()])
table["normalized_score"] = evaluate.normalized_score(table["return_mean"], returns["random"].mean(),
                                                      returns["expert"].mean())
display(table)

# %% [markdown]
# ## Preference accuracy of each decoder (held-out pairs, App. C.3)

# %%
accuracy = {name: protocol.accuracy(decoder) for name, decoder in decoders.items()}
accuracy

# %% [markdown]
# ## The decoder curve (Fig. 6, Fig. 7): the planner with every checkpoint, validation episodes

# %%
curves = []
with torch_threads(available_cores()):  # lockstep batches fill every core (cdpc.threads)
    for variant, name in (("cdpc", "cdpc"), ("no_pref", "cdpc_no_pref"))[:2 if with_ablations else 1]:
        folder = files.decoder(seed, variant)
        curves.append(protocol.decoder_curve(
            name, ((it, StateDecoder.load(checkpoint_path(folder, it))) for it in checkpoint_iterations(folder))))
    # the curve's reference levels, on the same validation episodes
    validation_references = {name: float(protocol.returns(policies[name], f"{name} (validation)", True).mean())
                             for name in ("expert", "bc")}
curve = pd.concat(curves, ignore_index=True)
fig = plots.plot_decoder_curve(curve.assign(seed=seed), reference={"expert": validation_references["expert"],
                                                                    "BC": validation_references["bc"]},
                               title=f"{task}: decoder performance (seed {seed}, validation episodes)")
plots.show(fig)

# %%
normalized = {m: float(evaluate.normalized_score(r.mean(), returns["random"].mean(), returns["expert"].mean()))
              for m, r in returns.items()}
StageResults(files, seed, "evaluate").write(
    returns, episodes=eval_settings.episodes, curve=curve,
    per_method={"preference_accuracy": accuracy, "normalized_score": normalized},
    validation_episodes=eval_settings.validation_episodes, validation_references=validation_references)
