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
# # Baselines that learn a target policy from D_tar and the preferences alone
#
# Two of the paper's baselines never leave the target domain and never see a reward; each is
# measured by the same protocol as CDPC (`cdpc.evaluate`: the same evaluation episodes and
# initial states):
#
# | baseline | what it learns from | target information |
# |---|---|---|
# | **BC-top-X%** (X ∈ `bc_fractions`) | behaviour cloning of the best X% of D_tar's episodes, ranked by the Bradley–Terry fit to the labels | preferences |
# | **SAC-Off-RM** | offline SAC on D_tar with a reward model learned from the labels (Bradley–Terry over summed predicted rewards) | preferences |
#
# Their privileged sibling SAC-Off-TR, the same offline SAC on the true rewards, is a stage of
# its own (`sac_off_tr`, notebooks/sac_off_tr.py), so that this notebook stays on the
# learners' side of the reward firewall. Offline SAC here is plain SAC trained from a fixed
# replay buffer, without any conservatism, as the baseline is named; it may overestimate
# actions D_tar never tried.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
condition = ""  # a data sweep's condition SWEEP/VALUE (its own D_tar, cdpc.study.TaskFiles); "": the main study
baselines = {"bc_fractions": [0.1, 0.2, 0.5], "bc_iterations": 5000, "sac_gradient_steps": 10000,
             "reward_model_iterations": 2000, "reward_model_batch_pairs": 32}
sac = {"batch_size": 128, "learning_rate": 0.0003, "net_arch": [256, 256], "buffer_size": 100000,
       "learning_starts": 1000, "gamma": 0.99, "tau": 0.005, "train_freq": 1, "gradient_steps": 1}
episodes = 50  # evaluation.episodes: the evaluation episodes of every method
max_episode_steps = 0

# %%
from cdpc.stage import check_inputs

check_inputs("baselines", f"{task}/{seed}", condition=condition)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import numpy as np
import pandas as pd
from IPython.display import display

from cdpc import config, data as datasets, evaluate, experts, plots
from cdpc.baselines import predicted_rewards, train_offline_sac, train_reward_model
from cdpc.baselines.bc_top import clone_top_fraction
from cdpc.envs import make_env, pair
from cdpc.paths import project_root
from cdpc.results import StageResults, method_metrics
from cdpc.study import TaskFiles
from cdpc.rollouts import Stateless
from cdpc.threads import torch_threads

settings = config.validate_section("baselines", baselines)
sac_settings = config.validate_parts(experts={"sac": sac}, evaluation={"episodes": episodes},
                                     data={"max_episode_steps": max_episode_steps}).experts.sac
config.validate_run(task, seed)
files = TaskFiles(project_root(), task, condition)
domains = pair(task)
out = files.outputs.run(seed) / "baselines"
out.mkdir(parents=True, exist_ok=True)
plots.apply_style()

target = datasets.load_learner_dataset(files.target_dataset)  # the learners' view: no rewards
labels = datasets.PreferenceLabels.load(files.preferences)
env = make_env(domains.target_id)
low, high = env.action_space.low, env.action_space.high
env.close()
policies = {}

# %% [markdown]
# ## BC-top-X%

# %%
ranking = datasets.fit_bradley_terry(labels.train(), target.n_episodes)
with torch_threads(1):
    for fraction in settings.bc_fractions:
        bc, _ = clone_top_fraction(target, ranking, fraction, low=low, high=high, iterations=settings.bc_iterations,
                                   batch_size=sac_settings.batch_size, seed=seed * 1000 + 10)
        bc.save(out / f"bc_top_{round(100 * fraction)}.pt")
        policies[f"bc_top_{round(100 * fraction)}"] = Stateless(bc.act)

# %% [markdown]
# ## SAC-Off-RM: a reward model from the preferences, then offline SAC on its rewards

# %%
with torch_threads(1):
    reward_model, reward_losses = train_reward_model(target, labels.train(), iterations=settings.reward_model_iterations,
                                                     batch_pairs=settings.reward_model_batch_pairs, seed=seed)
    reward_model.save(out / "reward_model.pt")
    learned_rewards = predicted_rewards(reward_model, target.transitions)
    sac_rm = train_offline_sac(domains.target_id, target.transitions, learned_rewards,
                               gradient_steps=settings.sac_gradient_steps,
                               sac=sac_settings, seed=seed)
experts.save_expert(sac_rm, out / "sac_off_rm.zip")  # byte-stable, hash beside
policies["sac_off_rm"] = experts.expert_policy(sac_rm, deterministic=True)

# %% [markdown]
# ## Final returns (the evaluation episodes of CDPC)

# %%
with torch_threads(1):
    returns = {name: evaluate.episode_returns(policy, domains.target_id, episodes,
                                              max_episode_steps=max_episode_steps, label=name)
               for name, policy in policies.items()}
display(pd.DataFrame(method_metrics(returns)).T)

# %%
StageResults(files, seed, "baselines").write(returns, episodes=episodes,
                                             reward_model_final_loss=float(np.mean(reward_losses[-50:])))
