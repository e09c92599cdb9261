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
# # CDPC through a noisy dynamics model (App. F.1, Table 3): one α, one task and seed
#
# The planner imagines its candidates with the learned target dynamics. To see how much the
# result rests on that model, every state the model predicts gets Gaussian noise of std
# α × that dimension's range (max − min over D_tar's states), and CDPC (the trained decoder,
# the planner of params `mpc`) runs the **evaluation** episodes: the same initial states as
# every method's final return, so stage `model_noise_table` can pair each α with α = 0 and
# with SAC-Off-TR. Nothing is chosen here, so evaluation episodes are the right ones.
#
# With α = 0 no noise is drawn: with the random-shooting planner (model_noise.planner) the returns
# equal the `evaluate` stage's CDPC row.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
alpha = 0.05
planner = "random_shooting"  # model_noise.planner
gamma = 0.99
mpc = {"horizon": 20, "samples": 50, "noise_std": 0.05, "noise_on": "all", "iterations": 3, "elites": 5,
       "init_std": 0.05, "temperature": 1.0}
evaluation = {"episodes": 50, "validation_episodes": 5, "planners": ["random_shooting", "cem", "mppi"]}
max_episode_steps = 0  # data.max_episode_steps: 0 keeps the env's own episode length

# %%
from cdpc.stage import check_inputs

check_inputs("model_noise", f"{task}/{seed}/{alpha}")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import copy

from cdpc import config, evaluate
from cdpc.io import write_json
from cdpc.model_noise import NoisyDynamics, state_ranges
from cdpc.models import StateDecoder
from cdpc.paths import project_root
from cdpc.protocol import Protocol
from cdpc.study import ModelNoiseFiles
from cdpc.threads import available_cores, torch_threads

config.validate_parts(model_noise={"alphas": sorted({0.0, alpha}), "planner": planner})  # α, with the 0 it is paired with
protocol = Protocol.from_parameters(task, seed, mpc=mpc, evaluation=evaluation, gamma=gamma,
                                    max_episode_steps=max_episode_steps)
decoder = StateDecoder.load(protocol.files.decoder(seed, "cdpc") / "decoder.pt")
ranges = state_ranges(protocol.episodes)
noisy = copy.copy(protocol)  # the same protocol, planning through the noisy model
noisy.dynamics = NoisyDynamics(protocol.dynamics, alpha * ranges, seed=seed)
print(f"{task}, seed {seed}: α = {alpha}, noise std per dimension {[round(float(x), 4) for x in alpha * ranges]}")

# %%
with torch_threads(available_cores()):  # lockstep batches fill every core (cdpc.threads)
    returns = noisy.returns(noisy.agent(decoder, planner), f"CDPC, α = {alpha}")
print(f"mean return {returns.mean():.3f} over {len(returns)} evaluation episodes")

# %%
out = ModelNoiseFiles(project_root()).outputs.condition(task, seed, alpha)
out.parent.mkdir(parents=True, exist_ok=True)
write_json(out, {"task": task, "seed": seed, "alpha": alpha, "planner": planner,
                 "episodes": len(returns), "reset_seeds": [evaluate.EVALUATION_SEED + i for i in range(len(returns))],
                 "state_ranges": [float(x) for x in ranges], "returns": [float(x) for x in returns]})
