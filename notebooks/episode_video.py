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
# # App. E: a target episode of CDPC beside the source rendering of its decoded states
#
# The CDPC agent (the first learning seed's models and trained decoder, random shooting) runs
# evaluation episode 0 of the `evaluate` stage in the target env. Each target state it visits
# is decoded into a source state, and the source simulator is set to it and drawn. Left: the
# target arm as it moves; right: what the decoder says that state means in the source domain.
# The episode is the evaluation's own: its return is checked against `evaluate_returns.csv`.

# %% tags=["parameters"]
task = "reacher-3joints"
seeds = [0, 1, 2, 3, 4]  # study.seeds: the first one's agent is recorded
gamma = 0.99
mpc = {"horizon": 20, "samples": 50, "noise_std": 0.05, "noise_on": "all", "iterations": 3, "elites": 5,
       "init_std": 0.05, "temperature": 1.0}
evaluation = {"episodes": 50, "validation_episodes": 5, "planners": ["random_shooting", "cem", "mppi"]}
max_episode_steps = 0  # data.max_episode_steps: 0 keeps the env's own episode length

# %%
from cdpc.stage import check_inputs

check_inputs("episode_video", task)  # by hand: a missing input names the `dvc repro` target that makes it

# %%
import matplotlib.pyplot as plt
import numpy as np

from cdpc import plots, video
from cdpc.models import StateDecoder
from cdpc.paths import output_root, project_root
from cdpc.protocol import Protocol
from cdpc.results import StageResults
from cdpc.threads import torch_threads

seed = seeds[0]
protocol = Protocol.from_parameters(task, seed, mpc=mpc, evaluation=evaluation, gamma=gamma,
                                    max_episode_steps=max_episode_steps)
decoder = StateDecoder.load(protocol.files.decoder(seed, "cdpc") / "decoder.pt")
with torch_threads(1):
    episode = video.record_episode(protocol.agent(decoder), decoder, protocol.domains.target_id,
                                   protocol.domains.source_id, episode=0, max_episode_steps=max_episode_steps)

# %% [markdown]
# The episode is the evaluation stage's episode 0 of this seed (lockstep runs each episode with
# its own planner stream, so alone it takes the same actions, up to float reassociation).

# %%
returns = StageResults(protocol.files, seed, "evaluate").read_returns()
evaluated = float(returns.query("method == 'cdpc' and episode == 0")["return"].iloc[0])
print(f"return {episode.true_return:.6f}; the evaluate stage's episode 0: {evaluated:.6f}")
if not np.isclose(episode.true_return, evaluated, rtol=0, atol=1e-4):
    raise RuntimeError(f"the recorded episode's return {episode.true_return} is not the evaluation's {evaluated}")

# %%
out = output_root(project_root()) / "figures" / "video"
labels = (f"target {protocol.domains.target_id.removeprefix('cdpc/')}: CDPC acting",
          f"source {protocol.domains.source_id.removeprefix('cdpc/')}: decoded state")
video.write_gif(episode.target_frames, episode.source_frames, out / f"{task}.gif", labels)
plots.apply_style()
steps = np.linspace(0, len(episode.target_frames) - 1, 5).astype(int)  # a still strip of the same episode
fig, axes = plt.subplots(2, len(steps), figsize=(2.0 * len(steps), 4.4))
for column, step in enumerate(steps):
    for row, frames in enumerate((episode.target_frames, episode.source_frames)):
        axes[row, column].imshow(frames[step])
        axes[row, column].axis("off")
    axes[0, column].set_title(f"t = {step}", fontsize="small")
axes[0, 0].text(-0.1, 0.5, "target", transform=axes[0, 0].transAxes, rotation=90, va="center", ha="right")
axes[1, 0].text(-0.1, 0.5, "decoded\nsource", transform=axes[1, 0].transAxes, rotation=90, va="center", ha="right")
fig.suptitle(f"{task}: CDPC's evaluation episode 0 (seed {seed}, return {episode.true_return:.2f}) and its decoded "
             "source states\none episode, no interval", fontsize="medium")
plots.show(fig, out / f"{task}_strip")
