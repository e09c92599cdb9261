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
# # Expert policies (SAC)
#
# Every env of the study gets a SAC expert (App. C.2: batch 128, learning rate 3e-4 for Q,
# policy and α, 256×256 networks):
#
# * in a **source** env it is π_src, the pre-trained source policy CDPC transfers: the
#   dynamics-cycle loss (Eq. 3) asks it for actions at decoded states;
# * in a **target** env it produces the expert share α of the dataset D_tar and is the
#   performance reference of the normalised score. No learner ever sees it.
#
# Training checkpoints every `checkpoint_every` steps into a machine-local work folder
# (`.cdpc/experts/ENV`, one subfolder per settings): a killed stage, rerun, resumes from
# its last checkpoint to the byte-identical expert, and going back to earlier settings (a
# profile switch) finds its finished run there instead of retraining. Training episodes start
# from reset seeds far from every evaluation episode's. The learning curve is a DVC plot
# (`dvc plots show`).

# %% tags=["parameters"]
env = "Reacher-3joints-v0"
role = "target"
expert_steps = 40000
seed = 0
eval_every = 5000
eval_episodes = 10
checkpoint_every = 5000
sac = {"batch_size": 128, "learning_rate": 0.0003, "net_arch": [256, 256], "buffer_size": 100000,
       "learning_starts": 1000, "gamma": 0.99, "tau": 0.005, "train_freq": 1, "gradient_steps": 1}

# %%
import pandas as pd
from IPython.display import display

from cdpc import config, experts, plots
from cdpc.io import write_json, write_text
from cdpc.paths import output_root, project_root

params = config.validate_section("experts", dict(seed=seed, eval_every=eval_every, eval_episodes=eval_episodes,
                                                  checkpoint_every=checkpoint_every, sac=sac), partial=True)
env_id = config.source_env_id(env) if role == "source" else config.target_env_id(env)
if not isinstance(expert_steps, int) or expert_steps < 1:
    raise config.ParamsError(f"expert_steps = {expert_steps!r} is not allowed: expected an integer >= 1")
root = project_root()
out_root = output_root(root)  # where results go: scratch/ unless a pipeline stage runs this
out = out_root / "data" / "experts" / env
work = root / ".cdpc" / "experts" / env  # checkpoints: not a DVC output
plots.apply_style()

# %% [markdown]
# ## Train (or resume)

# %%
report = experts.train_expert(
    env_id, expert_steps, out,
    sac=params.sac, seed=params.seed, eval_every=params.eval_every,
    eval_episodes=params.eval_episodes, checkpoint_every=params.checkpoint_every, work_dir=work, progress=True,
)
report

# %% [markdown]
# ## Learning curve
#
# Evaluation return (deterministic actions, `eval_episodes` episodes with fresh initial
# states) against environment steps. SB3's published Reacher-v5 SAC expert scores
# −5.13 ± 2.24 for reference.

# %%
curve = pd.read_csv(out / "learning_curve.csv")
display(curve.tail())
fig = plots.plot_learning_curve(curve, title=f"{env}: SAC expert")
plots.show(fig)

# %%
(out_root / "metrics" / "experts").mkdir(parents=True, exist_ok=True)
write_text(out_root / "metrics" / "experts" / f"{env}_curve.csv", curve.to_csv(index=False))
# Only what the run computed: no timings, nor where it resumed from (the same expert either way).
metrics = {"env": env, "env_id": report.env_id, "role": role, "seed": params.seed, "steps": report.steps,
           "return_mean": report.return_mean, "return_std": report.return_std}
write_json(out_root / "metrics" / "experts" / f"{env}.json", metrics)
metrics
