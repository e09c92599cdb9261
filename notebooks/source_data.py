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
# # Source-domain data
#
# The source domain is fully accessible: its reward is known and its simulator can be
# reset anywhere. This stage records rollouts of the source expert π_src and of uniform
# random actions **with** their rewards, for the models that learn from source data (a
# learned, differentiable source dynamics model for L_dcc; DCC's forward model). It is a
# different domain from D_tar and its loader (`cdpc.data.load_source_dataset`) refuses
# target data.

# %% tags=["parameters"]
env = "Reacher-obsreward-v0"
seed = 0
transitions = 20000
expert_ratio = 0.5
max_episode_steps = 0

# %%
from cdpc.stage import check_inputs

check_inputs("data_source", env)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd
from IPython.display import display

from cdpc import config, data as datasets, experts, plots
from cdpc.io import write_json
from cdpc.paths import output_root, project_root

config.validate_section("data", {"seed": seed, "source_transitions": transitions, "max_episode_steps": max_episode_steps,
                                 "source_expert_ratio": expert_ratio}, partial=True)
env_id = config.source_env_id(env)
root = project_root()
out_root = output_root(root)  # where results go: scratch/ unless a pipeline stage runs this
out = out_root / "data" / "source" / env
plots.apply_style()

# %%
expert = experts.load_expert(root / "data" / "experts" / env / "expert.zip")
policy = experts.expert_policy(expert, deterministic=False, seed=seed)
episodes, metadata = datasets.collect_dataset(out / "episodes", env_id, policy, domain="source",
                                              transitions=transitions, expert_ratio=expert_ratio, seed=seed,
                                              max_episode_steps=max_episode_steps)
source_data = datasets.load_source_dataset(out / "episodes", expected_metadata=metadata)
by_behaviour = pd.DataFrame({"return": source_data.returns, "behaviour": source_data.behaviour})
display(by_behaviour.groupby("behaviour")["return"].describe())
fig = plots.plot_return_histogram(by_behaviour, title=f"{env}: returns of the source data")
plots.show(fig)

# %%
share = datasets.expert_share(episodes)
metrics = {
    "env": env,
    "episodes": source_data.n_episodes,
    "transitions": source_data.n_transitions,
    "expert_episode_share": float(share["episodes"]),
    "return_mean": float(source_data.returns.mean()),
    "seed": seed,
}
(out_root / "metrics" / "data").mkdir(parents=True, exist_ok=True)
write_json(out_root / "metrics" / "data" / f"{env}.json", metrics)
metrics
