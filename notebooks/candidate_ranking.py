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
# # The decoder on what the planner asks: ranking the candidates from one state
#
# L_pref teaches the decoder to rank whole D_tar trajectories, and held-out preference accuracy
# measures that. The planner asks a narrower question at every step: which of the m candidates
# it imagined from the current state does best over the next h steps? Here every decoder of
# this learning run drives the planner on the **validation** episodes, and at each state it
# visits its own candidates are also run in the real target env from that state
# (`cdpc.candidate_ranking`, which reads the true reward to measure, never to learn):
#
# - `imagined`: the rank correlation, among one state's candidates, of the planner's scores with
#   the candidates' true returns: the question as the planner asks it, through the model;
# - `real`: the same for the decoded return of the candidates' real states: the decoder alone;
# - `pick_gain` / `best_gain`: what the best-scored candidate gains over the candidates' mean,
#   and what the best candidate would.
#
# At most 50 states of an episode are measured, evenly spaced. A target env that cannot be set
# to an observation (robosuite) is not measured: the stage records that, and nothing else.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
gamma = 0.99
mpc = {"horizon": 20, "samples": 50, "noise_std": 0.05, "noise_on": "all", "iterations": 3, "elites": 5,
       "init_std": 0.05, "temperature": 1.0}
evaluation = {"episodes": 50, "validation_episodes": 5, "planners": ["random_shooting", "cem", "mppi"]}
max_episode_steps = 0  # data.max_episode_steps: 0 keeps the env's own episode length

# %%
from cdpc.stage import check_inputs

check_inputs("candidate_ranking", f"{task}/{seed}")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd

from cdpc import candidate_ranking
from cdpc.io import write_json, write_text
from cdpc.paths import project_root
from cdpc.protocol import Protocol
from cdpc.study import CandidateRankingFiles
from cdpc.threads import torch_threads

protocol = Protocol.from_parameters(task, seed, mpc=mpc, evaluation=evaluation, gamma=gamma,
                                    max_episode_steps=max_episode_steps)
decoders = candidate_ranking.study_decoders(protocol.files, seed)
domains = protocol.domains
measurable = candidate_ranking.measurable(domains.target_id)  # robosuite: its state is more than its observation
print(f"{task}, seed {seed}: {len(decoders)} decoders" + ("" if measurable else
      f"; {domains.target_id} cannot be set to an observation, so nothing is measured"))

# %% [markdown]
# ## Each decoder at the states its planner visits

# %%
per_state, summary = [pd.DataFrame(columns=[*candidate_ranking.STATE_COLUMNS, "method"])], {}
with torch_threads(1):  # one episode at a time: small batches, one thread is fastest
    for method, decoder in (decoders if measurable else {}).items():
        states = candidate_ranking.visited_states_ranking(
            protocol.agent(decoder), decoder, domains.target_id, protocol.evaluation.validation_episodes,
            domains.source_reward, domains.source_act_dim, max_episode_steps, label=method)
        per_state.append(states.assign(method=method))
        summary[method] = {**candidate_ranking.summarise(states), "preference_accuracy": protocol.accuracy(decoder)}
per_state = pd.concat(per_state, ignore_index=True)
pd.DataFrame(summary).T.round(3)

# %%
files = CandidateRankingFiles(project_root(), task).outputs
files.run(seed, ".json").parent.mkdir(parents=True, exist_ok=True)
write_text(files.run(seed, ".csv"), per_state.to_csv(index=False))
write_json(files.run(seed, ".json"), {"task": task, "seed": seed, "planner": "random_shooting", "measured": measurable,
                                      "validation_episodes": protocol.evaluation.validation_episodes,
                                      "samples": protocol.planner_settings.samples,
                                      "horizon": protocol.planner_settings.horizon, "decoders": summary})
