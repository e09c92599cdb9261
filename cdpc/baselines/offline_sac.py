"""Offline SAC: stable-baselines3's SAC trained from a fixed replay buffer, never acting.

This is the learner behind two of the paper's baselines, which differ only in the reward:
SAC-Off-TR (the true target reward, `cdpc.baselines.sac_off_tr`) and SAC-Off-RM (a reward
model fitted to the preferences, `cdpc.baselines.reward_model`). Every transition of D_tar
goes into the replay buffer once, with the reward it is given; then SAC takes gradient
steps on minibatches of that buffer and the env is never stepped or reset.

It is **plain SAC, without any conservatism** (no CQL penalty, no behaviour constraint), as
the baseline is named. Its critic is therefore free to overestimate actions the data never
tried, and its actor to exploit that; poor returns from it are part of what the baseline
shows, not a bug to fix here.

How SB3 is used without `learn` (which would collect experience):
  * `done` is the *termination* flag only. A truncation (time limit, or the end of the
    collection budget) is not the end of the MDP, so its next state is still bootstrapped.
  * Actions are stored rescaled to [-1, 1] (`policy.scale_action`), as SB3's own rollouts
    store them: the critic is trained on, and the actor emits, actions in that range.
  * `train` needs a logger and nothing else of `learn`'s set-up; a logger without outputs
    is attached, and the progress used by learning-rate schedules is kept up to date.
  * SB3's buffer draws minibatch indices from numpy's *global* RNG. Our buffer draws them
    from its own generator, seeded from `seed`, so no other code in the process can shift
    them. Torch's global RNG (the actor's sampled actions) is seeded by SB3 when the model
    is built, as for any SB3 model; nothing between that and training draws from it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.logger import configure
from tqdm import tqdm  # plain text bar: readable in logs and in papermill's captured stderr

from cdpc.config import SACParams
from cdpc.data.arrays import Transitions
from cdpc.envs import make_env
from cdpc.experts import _new_model

# Gradient steps per `model.train` call: the progress bar and the learning-rate schedule
# advance between calls. Large enough that the per-call overhead does not matter.
STEPS_PER_CALL = 500


class DatasetReplayBuffer(ReplayBuffer):
    """A replay buffer holding a fixed dataset, sampling indices from its own seeded generator."""

    def __init__(self, *args, seed: int, **kwargs):
        super().__init__(*args, **kwargs)
        self.index_generator = np.random.default_rng(seed)

    def sample(self, batch_size: int, env=None):
        upper_bound = self.buffer_size if self.full else self.pos
        rows = self.index_generator.integers(0, upper_bound, size=batch_size)
        return self._get_samples(rows, env=env)


def fill_replay_buffer(model: SAC, transitions: Transitions, rewards: np.ndarray, *, seed: int) -> DatasetReplayBuffer:
    """A buffer of exactly len(rewards) rows holding every transition once, in dataset order."""
    n = len(rewards)
    buffer = DatasetReplayBuffer(n, model.observation_space, model.action_space, device=model.device, n_envs=1,
                                 optimize_memory_usage=False,
                                 # `dones` below already exclude truncations; no timeout flags needed
                                 handle_timeout_termination=False, seed=seed)
    # Written as whole arrays (the buffer's layout is [rows, n_envs, ...]) rather than `add`
    # row by row, which would take minutes for a million transitions.
    buffer.observations[:, 0] = transitions.states
    buffer.next_observations[:, 0] = transitions.next_states
    buffer.actions[:, 0] = model.policy.scale_action(np.asarray(transitions.actions))
    buffer.rewards[:, 0] = rewards
    buffer.dones[:, 0] = np.asarray(transitions.terminations, dtype=np.float32)
    buffer.pos, buffer.full = 0, True
    return buffer


def _check_inputs(model: SAC, transitions: Transitions, rewards: np.ndarray) -> None:
    n = len(transitions.actions)
    if n == 0:
        raise ValueError("offline SAC needs at least one transition")
    if rewards.shape != (n,):
        raise ValueError(f"rewards must have shape ({n},) like the transitions, got {rewards.shape}")
    if not np.isfinite(rewards).all():
        raise ValueError("rewards contain NaN or inf")
    obs_shape, action_space = model.observation_space.shape, model.action_space
    for name in ("states", "next_states"):
        if np.shape(getattr(transitions, name)) != (n, *obs_shape):
            raise ValueError(f"transitions.{name} must have shape {(n, *obs_shape)} for this env, "
                             f"got {np.shape(getattr(transitions, name))}")
    actions = np.asarray(transitions.actions)
    if actions.shape != (n, *action_space.shape):
        raise ValueError(f"transitions.actions must have shape {(n, *action_space.shape)}, got {actions.shape}")
    tolerance = 1e-6  # float32 round-off of actions clipped to the bounds
    if (actions < action_space.low - tolerance).any() or (actions > action_space.high + tolerance).any():
        raise ValueError("transitions.actions lie outside the env's action bounds")


def train_offline_sac(env_id: str, transitions: Transitions, rewards: np.ndarray, *, gradient_steps: int,
                      sac: SACParams, seed: int, progress: bool = True, device: str = "auto") -> SAC:
    """SAC trained for `gradient_steps` steps on `transitions` labelled with `rewards` [N].

    transitions: e.g. `TargetDataset.transitions` (states, actions, next_states,
    terminations, ...; truncations are not terminal). The env `env_id` is built only for
    its spaces: it is never reset or stepped. From `sac`, the settings of the learner are
    used (batch size, learning rate, networks, gamma, tau); buffer_size becomes N, and
    learning_starts, train_freq and SACParams.gradient_steps, which pace online
    collection, do not apply. Deterministic for a seed on CPU ("auto": CUDA if available).
    """
    if isinstance(gradient_steps, bool) or not isinstance(gradient_steps, (int, np.integer)) or gradient_steps < 1:
        raise ValueError(f"gradient_steps must be a positive integer, got {gradient_steps!r}")
    rewards = np.asarray(rewards, dtype=np.float64)
    env = make_env(env_id)
    try:
        # A 1-row placeholder buffer: ours replaces it, and N rows twice could be a lot of memory.
        model = _new_model(env, dataclasses.replace(sac, buffer_size=1), seed, device)
        _check_inputs(model, transitions, rewards)
        model.replay_buffer = fill_replay_buffer(model, transitions, rewards, seed=seed)
        model.buffer_size = len(rewards)
        model.set_logger(configure(None, []))  # `train` records its losses; nothing is written

        done = 0
        with tqdm(total=gradient_steps, disable=not progress, unit="step", desc=f"offline SAC {env_id}",
                  dynamic_ncols=True) as bar:
            while done < gradient_steps:
                steps = min(STEPS_PER_CALL, gradient_steps - done)
                model._current_progress_remaining = 1.0 - done / gradient_steps  # as `learn` would set it
                model.train(gradient_steps=steps, batch_size=sac.batch_size)
                done += steps
                bar.update(steps)
                bar.set_postfix(critic_loss=f"{model.logger.name_to_value['train/critic_loss']:.4g}")
        model.policy.set_training_mode(False)
        return model
    finally:
        env.close()  # the model keeps a reference for its spaces; nothing will step it
