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
# # CAT-TR: PPO in the target with the true reward, through a frozen source policy
#
# CAT (You et al. 2022) learns the state-action correspondence *by acting*: the target policy
# is a_tar ~ N(H(π_src(G(s_tar))), σ), with G a state encoder (target → source), H an action
# encoder (source → target) and π_src the frozen source expert; PPO trains G, H, σ and a value
# network on the **true target reward** from `cat_tr.timesteps` interactions with the target env.
# It is the privileged baseline of the paper: it uses the reward the other methods never see,
# and target interaction they never get (its budget is reported beside its return).
#
# Its G is a target→source state decoder too, so it is also measured like CDPC's: the same
# planner with G as the decoder (Fig. 6, along PPO's training), and G's preference accuracy (Fig. 8).

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
gamma = 0.99
cat_tr = {"timesteps": 204800, "n_steps": 2048, "n_epochs": 10, "batch_size": 64, "learning_rate": 0.0003,
       "clip_range": 0.2, "checkpoint_every": 20480, "gamma": 0.99, "gae_lambda": 0.95, "encoder_hidden": [64, 64],
       "value_hidden": [64, 64], "normalizer_steps": 1000, "log_std_init": 0.0}
mpc = {"horizon": 20, "samples": 50, "noise_std": 0.05, "noise_on": "all", "iterations": 3, "elites": 5,
       "init_std": 0.05, "temperature": 1.0}
evaluation = {"episodes": 50, "validation_episodes": 5, "planners": ["random_shooting", "cem", "mppi"]}
max_episode_steps = 0

# %%
from cdpc.stage import check_inputs

check_inputs("cat_tr", f"{task}/{seed}")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd
from IPython.display import display

from cdpc import config, data as datasets, plots
from cdpc.baselines.cat_tr import cat_policy, checkpoint_iterations, checkpoint_path, train_cat
from cdpc.models import MLPMap
from cdpc.results import StageResults, method_metrics
from cdpc.protocol import Protocol
from cdpc.threads import available_cores, torch_threads

settings = config.validate_section("cat_tr", cat_tr)
protocol = Protocol.from_parameters(task, seed, mpc=mpc, evaluation=evaluation, gamma=gamma,
                                    max_episode_steps=max_episode_steps)
files = protocol.files
plots.apply_style()

# %% [markdown]
# ## PPO through the correspondences (or resume)

# %%
out = files.outputs.run(seed) / "cat_tr"
source_states = datasets.load_source_dataset(files.source_dataset).observations  # G's output statistics
result = train_cat(protocol.domains.target_id, files.source_expert, settings, seed=seed, out_dir=out,
                   max_episode_steps=max_episode_steps, source_states=source_states)
rollouts = pd.DataFrame({"step": result.log["timesteps"], "return_mean": result.log["window_return_mean"],
                         "return_std": 0.0})  # SB3's window: the last 100 training episodes
fig = plots.plot_learning_curve(rollouts, f"{task}: CAT-TR training episodes (seed {seed}, with exploration)")
plots.show(fig)
print(f"target interactions: {result.interactions}")

# %% [markdown]
# ## Final returns, G in the planner, and the decoder curve (validation episodes)

# %%
with torch_threads(available_cores()):  # lockstep batches fill every core (cdpc.threads)
    returns = {"cat_tr": protocol.returns(cat_policy(result.model), "CAT-TR"),
               "mpc_cat_tr": protocol.returns(protocol.agent(result.state_encoder), "planner + CAT's G")}
    accuracy = protocol.accuracy(result.state_encoder)
    curve = protocol.decoder_curve(
        "mpc_cat_tr", ((t, MLPMap.load(checkpoint_path(out, t))) for t in checkpoint_iterations(out)))
display(pd.DataFrame(method_metrics(returns)).T, curve)

# %%
StageResults(files, seed, "cat_tr").write(
    returns, episodes=protocol.evaluation.episodes, curve=curve, target_interactions=int(result.interactions),
    per_method={"preference_accuracy": {"cat_tr": accuracy, "mpc_cat_tr": accuracy},
                "target_interactions": {"cat_tr": int(result.interactions)}})
