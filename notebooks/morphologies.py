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
# # Fig. 4: the source and target morphologies of every domain pair
#
# Each pair of the study (`cdpc.envs.pairs.PAIR_TABLE`) as the simulator draws it: the source
# env, where π_src and the reward live, beside the target env, whose states, actions and
# dynamics differ. Every frame is the env's first state after `reset(seed=0)`, rendered headless
# (EGL) by the envs the pipeline trains and evaluates in, so what is shown is what is run:
# - Reacher: a 2-joint source arm (its reward read from the observation) against arms of 3 to
#   6 joints;
# - HalfCheetah and Walker2d: the standard bodies against a three-legged cheetah, a walker with
#   a heavy head, and a cheetah rewarded for standing;
# - robosuite: the Panda arm against the KUKA IIWA on Lift, Door and NutAssemblyRound, and the
#   Panda from Stack to PickPlace.

# %% tags=["parameters"]
pairs = "all"      # "all", or a list of pair names of cdpc.envs.pair_names()
frame_size = 240   # pixels, square

# %%
import numpy as np
import matplotlib.pyplot as plt
from tqdm.auto import tqdm

from cdpc import plots
from cdpc.envs import env_key, make_env, pair_names
from cdpc.envs.pairs import ENV_FAMILIES, PAIR_ENV_IDS
from cdpc.paths import output_root, project_root

names = list(pair_names()) if pairs == "all" else list(pairs)
unknown = [name for name in names if name not in PAIR_ENV_IDS]
if unknown or not names or not (isinstance(frame_size, int) and 32 <= frame_size <= 1024):
    raise ValueError(f"pairs must be 'all' or a non-empty list of {', '.join(pair_names())} (unknown: {unknown}); "
                     f"frame_size an int in [32, 1024] (got {frame_size!r})")
figures = output_root(project_root()) / "figures" / "morphologies"
plots.apply_style()


def first_frame(env_id: str) -> np.ndarray:
    """The env's first state after reset(seed=0), as an RGB image; each family names its size its own way."""
    size = ({"width": frame_size, "height": frame_size} if ENV_FAMILIES[env_id] == "mujoco"
            else {"render_size": (frame_size, frame_size)})
    # robosuite draws some objects' sizes (Lift's cube) from NumPy's global stream when it builds
    # a task, before any seed reaches it: seed that stream, or the frame differs per process
    np.random.seed(0)
    env = make_env(env_id, render_mode="rgb_array", **size)
    try:
        env.reset(seed=0)
        return np.asarray(env.render())
    finally:
        env.close()


# an env shared by several pairs (the Reacher source, the Panda Lift arm) is rendered once
env_ids = list(dict.fromkeys(env_id for name in names for env_id in PAIR_ENV_IDS[name]))
frames = {env_id: first_frame(env_id) for env_id in tqdm(env_ids, desc="rendering")}
print("rendered:", ", ".join(f"{env_key(env_id)} {frames[env_id].shape}" for env_id in env_ids))

# %% [markdown]
# Two pairs a row: source, then target.

# %%
columns = 2 if len(names) > 1 else 1
rows = -(-len(names) // columns)
fig, axes = plt.subplots(rows, 2 * columns, figsize=(2.3 * 2 * columns, 2.5 * rows + 0.6), squeeze=False)
for ax in axes.flat:
    ax.axis("off")
for index, name in enumerate(names):
    for side, (role, env_id) in enumerate(zip(("source", "target"), PAIR_ENV_IDS[name])):
        ax = axes[index // columns, 2 * (index % columns) + side]
        ax.imshow(frames[env_id])
        ax.set_title(f"{name}\n{role}: {env_key(env_id)}", fontsize="small")
fig.suptitle("The study's domain pairs: source (left) and target (right)\n"
             f"first state after reset(seed=0), {frame_size}×{frame_size} px, rendered by the pipeline's envs",
             fontsize="medium")
fig.tight_layout(rect=(0, 0, 1, 1 - 0.8 / fig.get_figheight()))  # room for the two-line title
figures.mkdir(parents=True, exist_ok=True)
plots.show(fig, figures / "fig4_morphologies")
