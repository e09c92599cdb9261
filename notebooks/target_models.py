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
# # The planner's learned models (Fig. 3)
#
# Cross-domain MPC imagines in the **target** domain, so it needs two target models, both
# learned from D_tar without its rewards (the reward firewall):
#
# - an **ensemble dynamics model** (5 members, each a 5 × 250 ReLU MLP predicting
#   normalised state deltas, as in the authors' code) trained on every transition of D_tar;
# - a **behaviour-cloned policy** (MLP 64-128-64-32, GELU, tanh), the planner's proposal. It
#   clones the best `bc_top_fraction` of D_tar's episodes, ranked by a Bradley–Terry model
#   fitted to the **preference labels** — never by the hidden returns, which the authors' code
#   used (DESIGN.md §2).
#
# With `decoder.dcc_form: model` it also trains a **source dynamics model** on source
# rollouts: the learned, differentiable form of L_dcc.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
condition = ""  # a data sweep's condition SWEEP/VALUE (its own D_tar, cdpc.study.TaskFiles); "": the main study
target_models = {"dynamics_members": 5, "dynamics_hidden": 200, "dynamics_layers": 3, "dynamics_iterations": 5000,
                 "bc_iterations": 5000, "bc_top_fraction": 0.2, "batch_size": 128}
dcc_form = "simulator"

# %%
from cdpc.stage import check_inputs

check_inputs("models", f"{task}/{seed}", condition=condition)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import numpy as np
import pandas as pd
import torch

from cdpc import config, data as datasets, plots
from cdpc.envs import make_env
from cdpc.io import write_json
from cdpc.models import BCPolicy, EnsembleDynamics, Normalizer, dynamics_normalizers, train_bc, train_dynamics
from cdpc.paths import project_root
from cdpc.study import TaskFiles
from cdpc.threads import torch_threads

settings = config.validate_section("target_models", target_models)
config.validate_section("decoder", {"dcc_form": dcc_form}, partial=True)
config.validate_run(task, seed)
files = TaskFiles(project_root(), task, condition)
out = files.outputs.models(seed)
out.mkdir(parents=True, exist_ok=True)
plots.apply_style()

target = datasets.load_learner_dataset(files.target_dataset)  # no rewards, no behaviour labels
labels = datasets.PreferenceLabels.load(files.preferences)
source = datasets.load_source_dataset(files.source_dataset)
print(f"D_tar: {target.n_episodes} episodes, {target.n_transitions} transitions; "
      f"{len(labels.train())} training pairs; source data: {source.n_transitions} transitions")

# %% [markdown]
# ## Target dynamics

# %%
def fit_dynamics(transitions, seed_offset: int) -> tuple[EnsembleDynamics, np.ndarray]:
    torch.manual_seed(seed * 1000 + seed_offset)
    model = EnsembleDynamics(transitions.states.shape[1], transitions.actions.shape[1],
                             members=settings.dynamics_members, hidden=settings.dynamics_hidden,
                             layers=settings.dynamics_layers, **dynamics_normalizers(transitions))
    loss = train_dynamics(model, transitions, iterations=settings.dynamics_iterations,
                          batch_size=settings.batch_size, seed=seed * 1000 + seed_offset)
    return model, loss


with torch_threads(1):
    dynamics, dynamics_loss = fit_dynamics(target.transitions, 1)
dynamics.save(out / "dynamics.pt")

# %% [markdown]
# ## BC policy on the preference-ranked best episodes

# %%
ranking = datasets.fit_bradley_terry(labels.train(), target.n_episodes)
best = datasets.top_fraction(ranking, settings.bc_top_fraction)
rows = np.isin(target.transitions.episode_index, best)
env = make_env(target.env_id)
low, high = env.action_space.low, env.action_space.high
env.close()
with torch_threads(1):
    torch.manual_seed(seed * 1000 + 2)
    bc = BCPolicy(target.observations.shape[1], target.actions.shape[1], low=low, high=high,
                  state_normalizer=Normalizer.from_data(target.transitions.states[rows]))
    bc_loss = train_bc(bc, target.transitions.states[rows], target.transitions.actions[rows],
                       iterations=settings.bc_iterations, batch_size=settings.batch_size, seed=seed * 1000 + 2)
bc.save(out / "bc.pt")
print(f"BC clones {len(best)} episodes ({rows.sum()} transitions)")

# %% [markdown]
# ## Source dynamics (the learned form of L_dcc)

# %%
source_loss = np.array([])
if dcc_form == "model":
    with torch_threads(1):
        source_dynamics, source_loss = fit_dynamics(source.transitions, 3)
    source_dynamics.save(out / "source_dynamics.pt")

# %%
curves = pd.concat([pd.DataFrame({"model": name, "iteration": np.arange(1, len(loss) + 1), "loss": loss})
                    for name, loss in (("target dynamics", dynamics_loss), ("source dynamics", source_loss),
                                       ("BC", bc_loss)) if len(loss)])
fig = plots.plot_model_losses(curves, title=f"{task}: model training (seed {seed})")
plots.show(fig)
metrics = {"task": task, "seed": seed, "bc_episodes": int(len(best)), "bc_transitions": int(rows.sum()),
           "target_dynamics_loss": float(dynamics_loss[-100:].mean()),
           "source_dynamics_loss": float(source_loss[-100:].mean()) if len(source_loss) else None, "bc_loss": float(bc_loss[-100:].mean())}
files.outputs.metrics(seed).mkdir(parents=True, exist_ok=True)
write_json(files.outputs.metrics(seed) / "models.json", metrics)
metrics
