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
# # Training the state decoder by preference consistency (Eq. 5)
#
# The decoder φθ⁻¹ (an LSTM over the target trajectory) maps every target state to a source
# state. Dynamics alignment alone cannot pin it down (the correspondence identifiability
# issue, see the gridworld notebook); CDPC adds the preferences:
#
#     L_total = L_pref + β1·L_dcc + β2·L_rec
#
# - **L_pref** (Eq. 2): decoded trajectories must keep the order of the labelled pairs under
#   the *source* return (discounted by γ; zero source actions, as the planner scores);
# - **L_dcc** (Eq. 3): stepping the source from φ⁻¹(s) with π_src's action must land on
#   φ⁻¹(s′), through the true simulator or a learned source model (`dcc_form`);
# - **L_rec** (Eq. 4): an encoder maps the decoded states back to the target states.
#
# `variant: no_pref` is the ablation of Fig. 7: the same loop without L_pref. The decoder
# is saved untrained and every `checkpoint_every` steps: the curve of Fig. 6.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
variant = "cdpc"
condition = ""  # a data sweep's condition SWEEP/VALUE (its own D_tar, cdpc.study.TaskFiles); "": the main study
decoder = {"iterations": 500, "batch_pairs": 32, "lr": 0.001, "gamma": 0.99, "beta_dcc": 0.1, "beta_rec": 0.3,
           "dcc_form": "simulator", "dcc_transitions": 3200, "checkpoint_every": 50, "hidden": 128, "dropout": 0.1}

# %%
from cdpc.stage import check_inputs

check_inputs("decoder", f"{task}/{seed}/{variant}", condition=condition)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd

from cdpc import config, data as datasets, experts, plots
from cdpc.decoder_training import LOG_FILE, checkpoint_iterations, source_side, train_decoder
from cdpc.envs import pair
from cdpc.evaluate import preference_accuracy
from cdpc.io import write_json
from cdpc.models import EnsembleDynamics, StateDecoder
from cdpc.paths import project_root
from cdpc.stage import VARIANTS
from cdpc.study import TaskFiles
from cdpc.threads import torch_threads

settings = config.validate_section("decoder", decoder)
config.validate_run(task, seed)
if variant not in VARIANTS:
    raise config.ParamsError(f"variant = {variant!r} is not allowed: expected one of {', '.join(VARIANTS)}")
files = TaskFiles(project_root(), task, condition)
domains = pair(task)
plots.apply_style()

target = datasets.load_learner_dataset(files.target_dataset)  # the reward firewall: no rewards here
labels = datasets.PreferenceLabels.load(files.preferences)
source_states = datasets.load_source_dataset(files.source_dataset).observations
source_model = EnsembleDynamics.load(files.models(seed) / "source_dynamics.pt") if settings.dcc_form == "model" else None
source = source_side(domains, experts.load_expert(files.source_expert, device="cpu"), source_states,
                     settings.dcc_form, source_model)

# %% [markdown]
# ## Train (or resume from the last checkpoint)

# %%
out = files.outputs.decoder(seed, variant)
with torch_threads(1):
    final = train_decoder(target, labels.train(), source, settings, out, seed=seed, use_preferences=variant == "cdpc")

# %% [markdown]
# ## Losses and preference accuracy
#
# Preference accuracy (App. C.3) on the **held-out** pairs (trajectories no training pair
# uses): the share whose decoded source returns keep the teacher's order.

# %%
log = pd.read_csv(out / LOG_FILE)
episodes = datasets.PaddedEpisodes(target)
heldout = labels.heldout_pairs()
accuracy = pd.DataFrame([
    {"iteration": it, "preference_accuracy": preference_accuracy(
        StateDecoder.load(out / "checkpoints" / f"decoder_{it:05d}.pt"), episodes, heldout, domains.source_reward,
        domains.source_act_dim, settings.gamma)}
    for it in checkpoint_iterations(out)])
fig = plots.plot_decoder_training(log, accuracy, title=f"{task}: decoder training ({variant}, seed {seed})")
plots.show(fig)
accuracy

# %%
files.outputs.metrics(seed).mkdir(parents=True, exist_ok=True)
write_json(files.outputs.metrics(seed) / f"decoder_{variant}.json", {
    "task": task, "seed": seed, "variant": variant, "iterations": settings.iterations,
    "final_loss": float(log["loss"].iloc[-20:].mean()), "final_pref_loss": float(log["pref"].iloc[-20:].mean()),
    "final_dcc_loss": float(log["dcc"].iloc[-20:].mean()), "final_rec_loss": float(log["rec"].iloc[-20:].mean()),
    "heldout_preference_accuracy": float(accuracy["preference_accuracy"].iloc[-1]),
    "untrained_preference_accuracy": float(accuracy["preference_accuracy"].iloc[0]),
})
