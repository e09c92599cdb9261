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
# # The target dataset D_tar and its preference labels
#
# CDPC learns from two things it gets from the target domain, neither of them the reward:
#
# 1. **D_tar**, trajectories of a behaviour policy: a share α of the episodes from the
#    target expert (stochastic actions), the rest uniform random actions (D4RL style, paper
#    App. C.2). Every episode starts from its own initial state.
# 2. **Preference labels** over pairs of D_tar trajectories, from a scripted teacher that
#    reads the hidden true returns: deterministic or Bradley–Terry, with a share of labels
#    flipped (Fig. 10) and an optional "equal" threshold. A held-out set of pairs, on
#    trajectories no training pair uses, measures preference accuracy (App. C.3).
#
# The **reward firewall**: learners load D_tar through `cdpc.data.load_learner_dataset`, a
# view with no rewards in any form (nor which episodes the expert made). Only the teacher,
# the `*-TR` baselines and evaluation read true rewards, through `cdpc.data.true_returns`.

# %% tags=["parameters"]
env = "Reacher-3joints-v0"
task = ""       # under a data condition, the task whose D_tar this is (its copy of the target expert)
condition = ""  # a data sweep's condition SWEEP/VALUE (cdpc.study.TaskFiles); "": the main study's D_tar of env
seed = 0
transitions = 50000
expert_ratio = 0.2
max_episode_steps = 0
preferences = {"seed": 0, "n_pairs": 2000, "n_heldout_pairs": 500, "heldout_fraction": 0.2, "teacher": "deterministic",
               "temperature": 1.0, "flip_ratio": 0.0, "equal_threshold": 0.0}

# %%
from cdpc.stage import check_inputs

check_inputs("data_target", task if condition else env, condition=condition)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import pandas as pd
from IPython.display import display

from cdpc import config, data as datasets, experts, plots
from cdpc.io import write_json
from cdpc.paths import output_root, project_root
from cdpc.study import TaskFiles

config.validate_section("data", {"seed": seed, "transitions": transitions, "expert_ratio": expert_ratio,
                                 "max_episode_steps": max_episode_steps}, partial=True)
preference_settings = config.validate_section("preferences", preferences)
env_id = config.target_env_id(env)
root = project_root()
if condition:  # the task's own copy of the target expert; D_tar and its report under the condition
    files = TaskFiles(root, task, condition)
    if files.target_env != env:
        raise config.ParamsError(f"env = {env!r} is not task {task!r}'s target env ({files.target_env})")
    expert_path, out, metrics_path = files.target_expert, files.outputs.target_inputs, files.outputs.target_data_metrics
else:
    out_root = output_root(root)  # where results go: scratch/ unless a pipeline stage runs this
    expert_path, out = root / "data" / "experts" / env / "expert.zip", out_root / "data" / "target" / env
    metrics_path = out_root / "metrics" / "data" / f"{env}.json"
plots.apply_style()

# %% [markdown]
# ## Collect
#
# The expert acts with **stochastic** SAC actions, as in the authors' datasets, so expert
# episodes vary; the sampling is seeded, so the dataset is reproducible.

# %%
expert = experts.load_expert(expert_path)
policy = experts.expert_policy(expert, deterministic=False, seed=seed)
episodes, _ = datasets.collect_dataset(out / "episodes", env_id, policy, domain="target",
                                       transitions=transitions, expert_ratio=expert_ratio, seed=seed,
                                       max_episode_steps=max_episode_steps)
share = datasets.expert_share(episodes)
print(f"{len(episodes)} episodes, {sum(e.length for e in episodes)} transitions; expert share {share}")

# %% [markdown]
# ## The teacher's view: true returns by behaviour
#
# Only the teacher and evaluation may read these (`true_returns`, `read_behaviour`).

# %%
returns = datasets.true_returns(out / "episodes")
behaviour = datasets.read_behaviour(out / "episodes")
by_behaviour = pd.DataFrame({"return": returns, "behaviour": behaviour})
display(by_behaviour.groupby("behaviour")["return"].describe())
fig = plots.plot_return_histogram(by_behaviour, title=f"{env}: returns in D_tar")
plots.show(fig)

# %% [markdown]
# ## Preference labels
#
# The scripted teacher labels pairs from the hidden returns. A ranking of trajectories is
# then fitted **to the labels alone** (Bradley–Terry); the methods that need "the best X%
# of D_tar" use it, never the returns. Its rank correlation with the true returns says how
# much the labels reveal.

# %%
labels = datasets.make_preferences(returns, preference_settings)
labels.save(out / "preferences")
train = labels.train()
scores = datasets.fit_bradley_terry(train, labels.n_trajectories)
spearman = float(pd.Series(scores).corr(pd.Series(returns), method="spearman"))
decided = train.label != 0.5
agrees = (train.label[decided] == 1) == (returns[train.first[decided]] > returns[train.second[decided]])
print(f"{len(train.first)} training pairs, {len(labels.heldout_pairs().first)} held out; "
      f"labels agreeing with the true order: {agrees.mean():.3f}; ranking vs returns: Spearman {spearman:.3f}")

# %%
metrics = {
    "env": env,
    "episodes": len(episodes),
    "transitions": int(sum(e.length for e in episodes)),
    "expert_episode_share": float(share["episodes"]),
    "expert_transition_share": float(share["transitions"]),
    "return_mean": float(returns.mean()),
    "return_expert_mean": float(returns[behaviour == "expert"].mean()) if (behaviour == "expert").any() else None,
    "return_random_mean": float(returns[behaviour == "random"].mean()) if (behaviour == "random").any() else None,
    "pairs": int(len(train.first)),
    "heldout_pairs": int(len(labels.heldout_pairs().first)),
    "equal_labels": int((train.label == 0.5).sum()),
    "label_agreement_with_returns": float(agrees.mean()),
    "ranking_spearman_with_returns": spearman,
    "seed": seed,
}
metrics_path.parent.mkdir(parents=True, exist_ok=True)
write_json(metrics_path, metrics)
metrics
