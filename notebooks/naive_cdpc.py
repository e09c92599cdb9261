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
# # The naive method of Appendix B (Fig. 12): π_src acting through a state decoder and an action encoder
#
# Before CDPC's planner, the paper tried the obvious transfer: decode the target state,
# let the source expert act, encode its action back into the target,
#
#     a_tar = ψ(π_src(φ⁻¹(s_tar))),
#
# with both maps trained by preference consistency. Here φ⁻¹ is CDPC's trained decoder
# (stage `decoder`), and the action encoder ψ is trained in the reverse direction: pairs of
# *source* trajectories, labelled by their true source returns, are carried into the target
# by CDPC's encoder φ and ψ, and must keep their order under a target reward model learned
# from the target preferences (SAC-Off-RM's reward model, stage `baselines`). No true target
# reward is read; the paper reports the method as poor and unstable.

# %% tags=["parameters"]
task = "reacher-3joints"
seed = 0
naive_cdpc = {"iterations": 1000, "batch_pairs": 32, "lr": 0.001, "checkpoint_every": 100, "source_pairs": 5000,
         "hidden": [64, 64], "equal_threshold": 0.0}
evaluation = {"episodes": 50, "validation_episodes": 5, "planners": ["random_shooting", "cem", "mppi"]}
max_episode_steps = 0

# %%
from cdpc.stage import check_inputs

check_inputs("naive_cdpc", f"{task}/{seed}")  # by hand: a missing input names the `dvc repro` target that makes it

# %%
from IPython.display import display

from cdpc import config, data as datasets, evaluate, experts, plots
from cdpc.baselines import RewardModel
from cdpc.baselines.naive_cdpc import NaivePolicy, checkpoint_iterations, checkpoint_path, train_action_encoder
from cdpc.envs import make_env, pair
from cdpc.models import MLPMap, StateDecoder, StateEncoder
from cdpc.paths import project_root
from cdpc.results import StageResults
from cdpc.study import TaskFiles
from cdpc.threads import torch_threads

settings = config.validate_section("naive_cdpc", naive_cdpc)
eval_settings = config.validate_section("evaluation", evaluation)
config.validate_section("data", {"max_episode_steps": max_episode_steps}, partial=True)
config.validate_run(task, seed)
files = TaskFiles(project_root(), task)
domains = pair(task)
plots.apply_style()

source = datasets.load_source_dataset(files.source_dataset)
decoder = StateDecoder.load(files.decoder(seed, "cdpc") / "decoder.pt")
state_encoder = StateEncoder.load(files.decoder(seed, "cdpc") / "encoder.pt")
reward_model = RewardModel.load(files.run(seed) / "baselines" / "reward_model.pt")  # fitted to the labels only
source_expert = experts.load_expert(files.source_expert, device="cpu")
env = make_env(domains.target_id)
low, high = env.action_space.low, env.action_space.high
env.close()

# %% [markdown]
# ## Train the action encoder ψ (or resume)

# %%
out = files.outputs.run(seed) / "naive_cdpc"
with torch_threads(1):
    action_encoder, log = train_action_encoder(source, state_encoder, reward_model, low, high, settings,
                                               seed=seed, out_dir=out)
display(log.tail())


def returns_of(policy, label: str, validation: bool = False):
    n = eval_settings.validation_episodes if validation else eval_settings.episodes
    return evaluate.episode_returns(policy, domains.target_id, n, validation=validation,
                                    max_episode_steps=max_episode_steps, label=label)

# %% [markdown]
# ## Fig. 12 (b): the policy's return along training (validation episodes), and its final return

# %%
with torch_threads(1):
    checkpoints = ((it, MLPMap.load(checkpoint_path(out, it))) for it in checkpoint_iterations(out))
    curve = evaluate.checkpoint_curve(
        "naive_cdpc", checkpoints,
        lambda psi: returns_of(NaivePolicy(source_expert, decoder, psi), "naive CDPC checkpoint", True).mean())
    returns = {"naive_cdpc": returns_of(NaivePolicy(source_expert, decoder, action_encoder), "naive CDPC")}
fig = plots.plot_decoder_curve(curve.assign(seed=seed), {}, title=f"{task}: naive CDPC (seed {seed})",
                               xlabel="action-encoder training iterations")
plots.show(fig)
display(curve)

# %%
StageResults(files, seed, "naive_cdpc").write(returns, episodes=eval_settings.episodes, curve=curve,
                                              final_loss=float(log["loss"].tail(50).mean()))
