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
# # One condition of a planner sweep: one value of one key, on validation episodes
#
# A sweep (params `sweeps.<name>`) varies one planner key, e.g. `mpc.noise_std`; this notebook
# runs one of its values for one task and learning seed: the cross-domain planner with that
# seed's models and trained CDPC decoder, the planner settings of params `mpc` with the one
# key replaced, for each of the sweep's planners.
#
# Only **validation** episodes run here (reset seeds `cdpc.evaluate.VALIDATION_SEED + i`), the
# same for every value, method and seed: choosing a value by them never sees the evaluation's
# initial states. Stage `sweep_figures@<name>` aggregates the conditions.

# %% tags=["parameters"]
sweep = "planner_noise"
task = "reacher-3joints"
seed = 0
key = "mpc.noise_std"
value = 0.0
methods = ["random_shooting"]
episodes = 10
gamma = 0.99
mpc = {"horizon": 20, "samples": 50, "noise_std": 0.05, "noise_on": "all", "iterations": 3, "elites": 5,
       "init_std": 0.05, "temperature": 1.0}
max_episode_steps = 0  # data.max_episode_steps: 0 keeps the env's own episode length

# %%
from cdpc.stage import check_inputs

check_inputs("sweep_planner", f"{sweep}/{task}/{seed}/{value}")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
from cdpc import config, evaluate
from cdpc.io import write_json
from cdpc.models import StateDecoder
from cdpc.paths import project_root
from cdpc.protocol import Protocol
from cdpc.study import SweepFiles
from cdpc.threads import available_cores, torch_threads

planner_settings = config.sweep_condition(config.validate_section("mpc", mpc), key, value, methods, f"sweeps.{sweep}")
# the validation episodes alone: Protocol.returns(validation=False) would need `episodes`, which this lacks
validation = config.validate_section("evaluation", {"validation_episodes": episodes}, partial=True)
protocol = Protocol.from_parameters(task, seed, mpc=planner_settings, evaluation=validation, gamma=gamma,
                                    max_episode_steps=max_episode_steps)
files = protocol.files
decoder = StateDecoder.load(files.decoder(seed, "cdpc") / "decoder.pt")
print(f"{task}, seed {seed}: {key} = {value}, {episodes} validation episodes")

# %%
with torch_threads(available_cores()):  # lockstep batches fill every core (cdpc.threads)
    returns = {method: protocol.returns(protocol.agent(decoder, method), f"{method}, {key} = {value}",
                                        validation=True) for method in methods}
{method: round(float(r.mean()), 3) for method, r in returns.items()}

# %%
out = SweepFiles(project_root(), sweep).outputs.condition(task, seed, value)
out.parent.mkdir(parents=True, exist_ok=True)
write_json(out, {"sweep": sweep, "task": task, "seed": seed, "key": key, "value": value, "episodes": episodes,
                 "reset_seeds": [evaluate.VALIDATION_SEED + i for i in range(episodes)],
                 "returns": {method: [float(x) for x in r] for method, r in returns.items()}})
