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
# # DCC and CMD: correspondences from unpaired data, without reward or preferences
#
# The two unsupervised baselines of the paper learn a state map G (target → source) and
# action maps P (target → source) and H (source → target) from D_tar and the source data
# alone, by dynamics cycle consistency through a source forward model F_src trained first
# and frozen, and adversarial alignment of the mapped states with the source's:
#
# | `method` | what it is (`cdpc/baselines/`) |
# |---|---|
# | `dcc` | DCC (Zhang et al. 2021): a state discriminator; rounds alternating the state map and the action maps (`dcc.py`) |
# | `cmd` | CMD (Gui et al. 2023), built from its description: a discriminator on transitions (G(s), G(s′)); all maps trained jointly (`cmd.py`) |
#
# Then π_src acts in the target through them, a_tar = H(π_src(G(s))) — the method's own
# policy (row `dcc` / `cmd`). G is a target→source state decoder too, so it is also measured
# the way CDPC's decoder is: in the same planner (row `mpc_dcc` / `mpc_cmd`; Fig. 6 along
# training) and by its held-out preference accuracy (Fig. 8). This is where the
# correspondence identifiability issue should show: nothing ties G to the task.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
method = "dcc"
condition = ""  # a data sweep's condition SWEEP/VALUE (its own D_tar, cdpc.study.TaskFiles); "": the main study
settings = {"source_model_iterations": 5000, "rounds": 3, "steps_per_round": 7000, "batch_size": 32, "lr": 0.0001,
            "adversarial_weight": 10.0, "dynamics_weight": 100.0, "action_cycle_weight": 30.0,
            "checkpoint_every": 3500, "hidden": [64, 256], "action_hidden": [64, 256], "discriminator_hidden": [64, 64]}
gamma = 0.99
mpc = {"horizon": 20, "samples": 50, "noise_std": 0.05, "noise_on": "all", "iterations": 3, "elites": 5,
       "init_std": 0.05, "temperature": 1.0}
evaluation = {"episodes": 50, "validation_episodes": 5, "planners": ["random_shooting", "cem", "mppi"]}
max_episode_steps = 0

# %%
from cdpc.stage import check_inputs

check_inputs(method, f"{task}/{seed}", condition=condition)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd
from IPython.display import display

from cdpc import config, data as datasets, experts, plots
from cdpc.baselines import cmd, correspondence, dcc
from cdpc.models import MLPMap
from cdpc.results import StageResults, method_metrics
from cdpc.protocol import Protocol
from cdpc.threads import available_cores, torch_threads

TRAINERS = {"dcc": dcc.train_dcc, "cmd": cmd.train_cmd}
if method not in TRAINERS:
    raise config.ParamsError(f"method = {method!r} is not allowed: expected one of {', '.join(TRAINERS)}")
method_settings = config.validate_section(method, settings)
protocol = Protocol.from_parameters(task, seed, condition=condition, mpc=mpc, evaluation=evaluation, gamma=gamma,
                                    max_episode_steps=max_episode_steps)
train, files = TRAINERS[method], protocol.files
plots.apply_style()

target = datasets.load_learner_dataset(files.target_dataset)  # the reward firewall: no rewards, no labels
source = datasets.load_source_dataset(files.source_dataset)
source_expert = experts.load_expert(files.source_expert, device="cpu")

# %% [markdown]
# ## The source forward model F_src (trained first, then frozen), and the maps (or resume)

# %%
out = files.outputs.run(seed) / method
out.mkdir(parents=True, exist_ok=True)
with torch_threads(1):
    source_model = correspondence.fit_source_model(source, iterations=method_settings.source_model_iterations,
                                                   seed=seed)
    source_model.save(out / "source_model.pt")
    result = train(target, source, source_model, method_settings, seed=seed, out_dir=out)
log = result.log
# each loss term, a running mean over 200 steps (DCC logs each term only in its own phase)
fig = plots.plot_model_losses(
    pd.concat([pd.DataFrame({"model": term, "iteration": log["step"],
                             "loss": log[term].abs().rolling(200, min_periods=1).mean()})
               for term in ("dynamics", "adversarial", "action_cycle") if log[term].notna().any()]).dropna(),
    f"{task}: {method.upper()} training losses (seed {seed})")
plots.show(fig)

# %% [markdown]
# ## Final returns, G in the planner, preference accuracy, and the decoder curve

# %%
with torch_threads(available_cores()):  # lockstep batches fill every core (cdpc.threads)
    returns = {method: protocol.returns(correspondence.MappedSourcePolicy(source_expert, result.state_map,
                                                                          result.target_action_map),
                                        f"{method}: pi_src through the maps"),
               f"mpc_{method}": protocol.returns(protocol.agent(result.state_map), f"planner + {method}'s G")}
    accuracy = protocol.accuracy(result.state_map)
    curve = protocol.decoder_curve(
        f"mpc_{method}", ((step, MLPMap.load(correspondence.checkpoint_path(out, step)))
                          for step in correspondence.checkpoint_iterations(out)))
display(pd.DataFrame(method_metrics(returns)).T, curve)

# %%
StageResults(files, seed, method).write(returns, episodes=protocol.evaluation.episodes, curve=curve,
                                        per_method={"preference_accuracy": {method: accuracy}},
                                        final_dynamics_loss=float(log["dynamics"].dropna().tail(200).mean()))
