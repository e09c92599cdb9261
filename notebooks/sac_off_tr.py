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
# # SAC-Off-TR: offline SAC on D_tar with the true target rewards (a privileged baseline)
#
# The same offline SAC as SAC-Off-RM (stage `baselines`), on the same transitions of D_tar,
# but each labelled with its **true** target reward, which CDPC and every other learner never
# see. It is a stage of its own so that reading the rewards is confined to the stages that
# are privileged by design (this one, the teacher's `data_target`, CAT-TR); the reward-free
# baselines stay in `baselines`. Measured by the same protocol as CDPC (`cdpc.evaluate`: the
# same evaluation episodes and initial states).
#
# Offline SAC here is plain SAC trained from a fixed replay buffer, without any conservatism,
# as the baseline is named; it may overestimate actions D_tar never tried.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
condition = ""  # a data sweep's condition SWEEP/VALUE (its own D_tar, cdpc.study.TaskFiles); "": the main study
gradient_steps = 10000  # baselines.sac_gradient_steps: the same as SAC-Off-RM's
sac = {"batch_size": 128, "learning_rate": 0.0003, "net_arch": [256, 256], "buffer_size": 100000,
       "learning_starts": 1000, "gamma": 0.99, "tau": 0.005, "train_freq": 1, "gradient_steps": 1}
episodes = 50  # evaluation.episodes: the evaluation episodes of every method
max_episode_steps = 0

# %%
from cdpc.stage import check_inputs

check_inputs("sac_off_tr", f"{task}/{seed}", condition=condition)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd
from IPython.display import display

from cdpc import config, data as datasets, evaluate, experts
from cdpc.baselines import train_offline_sac
from cdpc.baselines.sac_off_tr import true_reward_transitions
from cdpc.envs import pair
from cdpc.paths import project_root
from cdpc.results import StageResults, method_metrics
from cdpc.study import TaskFiles
from cdpc.threads import torch_threads

sac_settings = config.validate_parts(baselines={"sac_gradient_steps": gradient_steps}, experts={"sac": sac},
                                     evaluation={"episodes": episodes},
                                     data={"max_episode_steps": max_episode_steps}).experts.sac
config.validate_run(task, seed)
files = TaskFiles(project_root(), task, condition)
domains = pair(task)
out = files.outputs.run(seed) / "sac_off_tr"
out.mkdir(parents=True, exist_ok=True)

target = datasets.load_learner_dataset(files.target_dataset)  # the transitions; their rewards come next

# %% [markdown]
# ## Offline SAC on the true rewards

# %%
# SAC is seeded when it is built (SB3 seeds torch, numpy and random from `seed`), and its
# minibatches come from the buffer's own generator: nothing else in the process shifts it.
with torch_threads(1):
    sac_tr = train_offline_sac(domains.target_id, target.transitions, true_reward_transitions(files.target_dataset),
                               gradient_steps=gradient_steps, sac=sac_settings, seed=seed)
experts.save_expert(sac_tr, out / "sac_off_tr.zip")  # byte-stable, hash beside

# %% [markdown]
# ## Final returns (the evaluation episodes of CDPC)

# %%
with torch_threads(1):
    returns = {"sac_off_tr": evaluate.episode_returns(experts.expert_policy(sac_tr, deterministic=True),
                                                      domains.target_id, episodes,
                                                      max_episode_steps=max_episode_steps, label="sac_off_tr")}
display(pd.DataFrame(method_metrics(returns)).T)

# %%
StageResults(files, seed, "sac_off_tr").write(returns, episodes=episodes)
