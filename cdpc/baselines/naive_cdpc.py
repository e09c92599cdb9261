"""The naive cross-domain preference method of the paper's Appendix B (Fig. 12): map states *and* actions.

Why it is here: the paper's first idea was to carry π_src into the target through two maps,

    a_tar = ψ(π_src(φ⁻¹(s_tar))),

a state decoder φ⁻¹ (target → source) and an action encoder ψ (source → target), both trained
by preference consistency. It reports the result as poor and unstable (Fig. 12b), which is
what motivates CDPC's decoder + MPC. This module rebuilds that baseline faithfully, so the
claim can be measured.

What is reused and what is new:

* φ⁻¹ is CDPC's own trained `StateDecoder` (an LSTM over the target trajectory) and φ (source
  → target state) CDPC's trained `StateEncoder`, both frozen here.
* ψ: A_src → A_tar is new: an `MLPMap` (64×64, tanh-bounded to the target action box) trained
  by preference consistency in the *reverse* direction. The source is fully accessible, so
  pairs of source trajectories are labelled by their true source returns; each source
  trajectory is carried into the target as transitions (φ(s_t), ψ(a_t), φ(s_{t+1})) and scored
  by a target reward model r̂ learned from the target preferences (`RewardModel`, frozen); the
  predicted target return of a trajectory is the undiscounted sum of r̂ over its real steps
  (the sum the reward model was fitted to). Bradley–Terry loss on those returns against the
  source labels; gradients reach ψ only.

    L(ψ) = BT( Σ_t r̂(φ(s_t), ψ(a_t), φ(s_{t+1})) over τ_i,  same over τ_j,  y_ij )

Pairs: `settings.source_pairs` (params `naive_cdpc`) distinct pairs of source episodes are drawn once from the
seed (`source_preference_pairs`) and every step samples `batch_pairs` of them with a seeded
torch.Generator, as decoder training samples its labelled target pairs.
φ is frozen, so the encoded states of every source transition are computed once, up front.

Reward firewall: no target dataset enters this module at all. Training reads the source
dataset (with its true *source* rewards, which the learner may see), CDPC's maps and the
learner's reward model (fitted to preference labels, never to true target rewards). The only
target-side inputs are the action box and, at inference, the observations of the episode.

Checkpoints (Fig. 12 plots the policy's return against them): ψ at iteration 0 (untrained)
and every `checkpoint_every` iterations, plus a resumable training state; a killed run
resumes to exactly the ψ an uninterrupted run would have produced.
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from cdpc import losses
from cdpc.baselines.reward_model import RewardModel, padded_episode_rows
from cdpc.config import NaiveParams
from cdpc.data.source import SourceDataset
from cdpc.experts import policy_actions
from cdpc.models import MLPMap, Normalizer, StateDecoder
from cdpc.models.normalizer import as_tensor, check_last_dim
from cdpc.resume import LOG_FILE, checkpoint_file, checkpoint_steps, resume_or_start, write_log, write_state
from cdpc.rollouts import LockstepPolicy, as_seeds

FINAL_FILE = "action_encoder.pt"
LOG_COLUMNS = ("iteration", "loss", "batch_pref_accuracy")
ENCODE_CHUNK = 65536  # rows of source transitions encoded by φ at a time


# ----------------------------------------------------------------------------- labelled source pairs


def source_preference_pairs(source: SourceDataset, n_pairs: int, seed: int, *, equal_threshold: float = 0.0
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`n_pairs` distinct pairs of source episodes labelled by their true source returns.

    Returns first [n], second [n] (episode indices, first != second, each unordered pair at
    most once, the order within a pair random) and label [n] float32: 1 when the first
    episode's undiscounted return is higher by more than `equal_threshold`, 0 when the
    second's is, 0.5 otherwise.
    """
    _check_source(source)
    episodes = source.n_episodes
    available = episodes * (episodes - 1) // 2
    if isinstance(n_pairs, bool) or not isinstance(n_pairs, (int, np.integer)) or not 1 <= n_pairs <= available:
        raise ValueError(f"n_pairs must be an integer in [1, {available}] for {episodes} source episodes, "
                         f"got {n_pairs!r}")
    rng = np.random.default_rng(seed)
    if available <= max(4 * n_pairs, 1_000_000):  # few enough: choose among all of them
        low, high = np.triu_indices(episodes, k=1)
        chosen = rng.choice(available, size=n_pairs, replace=False)
        low, high = low[chosen], high[chosen]
    else:  # many more than needed: draw at random, drop repeats, keep the first n in draw order
        drawn = np.empty((0, 2), dtype=np.int64)
        while len(drawn) < n_pairs:
            candidates = rng.integers(episodes, size=(2 * n_pairs, 2))
            candidates = np.sort(candidates[candidates[:, 0] != candidates[:, 1]], axis=1)
            drawn = np.concatenate([drawn, candidates])
            _, first_seen = np.unique(drawn[:, 0] * episodes + drawn[:, 1], return_index=True)
            drawn = drawn[np.sort(first_seen)]
        low, high = drawn[:n_pairs, 0], drawn[:n_pairs, 1]
    swap = rng.random(n_pairs) < 0.5
    first, second = np.where(swap, high, low), np.where(swap, low, high)
    gap = source.returns[first] - source.returns[second]
    label = np.where(gap > equal_threshold, 1.0, np.where(gap < -equal_threshold, 0.0, 0.5)).astype(np.float32)
    return first.astype(np.int64), second.astype(np.int64), label


# ----------------------------------------------------------------------------- the source seen in the target


class EncodedSourceEpisodes:
    """Every source transition as (φ(s), a_src, φ(s′)) in flat tensors, with its episodes' layout.

    φ is frozen, so the states are encoded once. `batch(episodes)` pads B episodes to
    [B, T_max, ·] (padding points at transition 0) with the mask [B, T_max] of real steps.
    """

    def __init__(self, source: SourceDataset, state_encoder: torch.nn.Module):
        steps = source.transitions
        with torch.no_grad():
            self.states = _encode(state_encoder, steps.states)
            self.next_states = _encode(state_encoder, steps.next_states)
        self.actions = torch.as_tensor(np.array(steps.actions, dtype=np.float32))
        self.starts = torch.as_tensor(np.array(source.episode_starts))
        self.lengths = torch.as_tensor(np.array(source.episode_lengths))

    def batch(self, episodes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        rows, mask = padded_episode_rows(self.starts[episodes], self.lengths[episodes])
        return self.states[rows], self.actions[rows], self.next_states[rows], mask


def _encode(state_encoder: torch.nn.Module, states: np.ndarray) -> torch.Tensor:
    chunks = [state_encoder(states[begin:begin + ENCODE_CHUNK]).detach().cpu().float()
              for begin in range(0, len(states), ENCODE_CHUNK)]
    return torch.cat(chunks)


def mapped_target_returns(action_encoder: torch.nn.Module, reward_model: torch.nn.Module, target_states: torch.Tensor,
                          source_actions: torch.Tensor, target_next_states: torch.Tensor,
                          mask: torch.Tensor) -> torch.Tensor:
    """Predicted target return [B] of source trajectories carried into the target.

    target_states, target_next_states [B, T, d_tar] (= φ(s), φ(s′)); source_actions [B, T, a_src];
    mask [B, T] the real steps. Σ_t r̂(φ(s_t), ψ(a_t), φ(s_{t+1})) over the real steps,
    undiscounted; differentiable in ψ.
    """
    target_actions = action_encoder(source_actions)
    features = torch.cat([target_states, target_actions, target_next_states], dim=-1)
    return (reward_model(features) * mask.to(target_actions.dtype)).sum(-1)


# ----------------------------------------------------------------------------- training ψ


def new_action_encoder(source: SourceDataset, target_action_low, target_action_high, settings: NaiveParams,
                       seed: int) -> MLPMap:
    """ψ with the source actions' statistics, bounded to the target action box, initialised from `seed`.

    The weights are drawn from `seed` without touching torch's global RNG.
    """
    low = np.asarray(target_action_low, dtype=np.float64).reshape(-1)
    high = np.asarray(target_action_high, dtype=np.float64).reshape(-1)
    if low.shape != high.shape or low.size == 0:
        raise ValueError(f"target_action_low and target_action_high must be vectors of one length, got "
                         f"shapes {np.shape(target_action_low)} and {np.shape(target_action_high)}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return MLPMap(source.actions.shape[1], low.size, hidden=settings.hidden, low=low, high=high,
                      in_normalizer=Normalizer.from_data(source.actions))


def checkpoint_path(out_dir: str | Path, iteration: int) -> Path:
    return checkpoint_file(out_dir, "action_encoder", iteration)


def checkpoint_iterations(out_dir: str | Path) -> list[int]:
    """The iterations of the action-encoder checkpoints in `out_dir`, ascending (0 = untrained)."""
    return checkpoint_steps(out_dir, "action_encoder")


def train_action_encoder(source: SourceDataset, state_encoder: torch.nn.Module, reward_model: RewardModel,
                         target_action_low, target_action_high, settings: NaiveParams, *, seed: int,
                         out_dir: str | Path, progress: bool = True) -> tuple[MLPMap, pd.DataFrame]:
    """Train ψ by reverse preference consistency (module docstring); return it and the log.

    source: the source dataset (true source rewards: the source is fully accessible);
    state_encoder: φ, source → target states (CDPC's trained StateEncoder), frozen;
    reward_model: the learner's target reward model, fitted to target preference labels, frozen;
    target_action_low/high: the target action box ψ is bounded to.
    Writes out_dir/action_encoder.pt, out_dir/checkpoints/action_encoder_XXXXX.pt,
    out_dir/training_log.csv; resumes from out_dir's training state when it is of the same
    run (settings, seed, pairs, φ and r̂).
    """
    _check_source(source)
    if not isinstance(settings, NaiveParams):
        raise TypeError(f"settings must be the params section naive_cdpc (NaiveParams), got {type(settings).__name__}")
    if not isinstance(reward_model, RewardModel):
        raise TypeError(f"reward_model must be the learner's RewardModel (fitted to preference labels), got "
                        f"{type(reward_model).__name__}")
    if not isinstance(state_encoder, torch.nn.Module):
        raise TypeError(f"state_encoder must be a torch module (source → target states), got "
                        f"{type(state_encoder).__name__}")
    action_encoder = new_action_encoder(source, target_action_low, target_action_high, settings, seed)
    if action_encoder.out_dim != reward_model.action_dim:
        raise ValueError(f"the target action box has {action_encoder.out_dim} dimensions, the reward model "
                         f"takes {reward_model.action_dim}")
    # frozen copies: the caller's models keep their modes and gather no gradients
    reward_model = copy.deepcopy(reward_model).cpu().eval().requires_grad_(False)
    state_encoder = copy.deepcopy(state_encoder).cpu().eval().requires_grad_(False)
    with torch.no_grad():
        encoded_dim = state_encoder(source.observations[:1]).shape[-1]
    if encoded_dim != reward_model.state_dim:
        raise ValueError(f"state_encoder maps source states to {encoded_dim} dimensions, the reward model "
                         f"takes target states of {reward_model.state_dim}")

    first, second, label = source_preference_pairs(source, settings.source_pairs, seed,
                                                   equal_threshold=settings.equal_threshold)
    out_dir = Path(out_dir)
    (out_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    run_id = {"settings": asdict(settings), "seed": seed, "episodes": source.n_episodes,
              "transitions": source.n_transitions,
              "inputs": _fingerprint([first, second, label, source.actions, source.returns],
                                     [state_encoder, reward_model, action_encoder])}

    episodes = EncodedSourceEpisodes(source, state_encoder)
    first, second = torch.as_tensor(first), torch.as_tensor(second)
    label = torch.as_tensor(label)
    optimizer = torch.optim.Adam(action_encoder.parameters(), lr=settings.lr)
    generator = torch.Generator().manual_seed(seed)  # which pairs each step
    modules, optimizers = {"action_encoder": action_encoder}, {"optimizer": optimizer}
    log, start = resume_or_start(out_dir, run_id, modules=modules, optimizers=optimizers, generator=generator,
                                 stale="action_encoder_*.pt",
                                 save_start=lambda: action_encoder.save(checkpoint_path(out_dir, 0)))

    action_encoder.train()
    bar = tqdm(range(start, settings.iterations), desc="action encoder", disable=not progress,
               initial=start, total=settings.iterations)
    for iteration in bar:
        pairs = torch.randint(len(first), (settings.batch_pairs,), generator=generator)
        trajectories = torch.cat([first[pairs], second[pairs]])  # [2B]: both of every pair in one pass
        returns = mapped_target_returns(action_encoder, reward_model, *episodes.batch(trajectories))
        returns_first, returns_second = returns.chunk(2)
        loss = losses.preference_loss(returns_first, returns_second, label[pairs])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

        decided = label[pairs] != 0.5
        agree = ((returns_first > returns_second) == (label[pairs] == 1))[decided].float().mean()
        log.append({"iteration": iteration + 1, "loss": loss.item(),
                    "batch_pref_accuracy": agree.item() if decided.any() else float("nan")})
        if progress and iteration % 10 == 0:
            bar.set_postfix(loss=f"{loss.item():.3f}")
        done = iteration + 1
        if done % settings.checkpoint_every == 0 or done == settings.iterations:
            action_encoder.eval().save(checkpoint_path(out_dir, done))
            action_encoder.train()
            write_state(out_dir, run_id, modules=modules, optimizers=optimizers, generator=generator, log=log,
                        step=done)

    action_encoder.eval()
    action_encoder.save(out_dir / FINAL_FILE)
    return action_encoder, write_log(out_dir / LOG_FILE, log, LOG_COLUMNS)


def _check_source(source) -> None:
    if not isinstance(source, SourceDataset):
        raise TypeError(f"source must be a SourceDataset (source episodes with their source rewards), got "
                        f"{type(source).__name__}")
    if source.n_episodes < 2:
        raise ValueError(f"the source dataset needs at least 2 episodes to form pairs, has {source.n_episodes}")


def _fingerprint(arrays: list[np.ndarray], models: list[torch.nn.Module]) -> str:
    """A short hash of the run's inputs, so a training state of other inputs is not resumed."""
    digest = hashlib.sha256()
    for array in arrays:
        digest.update(np.ascontiguousarray(array).tobytes())
    for model in models:
        for name, tensor in model.state_dict().items():
            digest.update(name.encode())
            digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


# ----------------------------------------------------------------------------- acting in the target


class NaivePolicy(LockstepPolicy):
    """obs_tar → a_tar = ψ(π_src(φ⁻¹(obs_0..obs_t))): the source expert acting through both maps.

    The decoder is an LSTM over the episode, so the policy carries the LSTM's state from step
    to step (the same decoding as running the decoder over the whole history, in O(1) a step),
    one row of it per episode of a lockstep batch (`cdpc.rollouts`); `reset(seeds)` starts every
    episode with a fresh history. π_src acts deterministically (the mean action).
    """

    def __init__(self, source_expert, decoder: StateDecoder, action_encoder: MLPMap):
        if not isinstance(decoder, StateDecoder):
            raise TypeError(f"decoder must be CDPC's StateDecoder (an LSTM over the trajectory), got "
                            f"{type(decoder).__name__}")
        if not isinstance(action_encoder, MLPMap):
            raise TypeError(f"action_encoder must be an MLPMap (ψ), got {type(action_encoder).__name__}")
        source_action_dim = int(np.prod(source_expert.action_space.shape))
        if action_encoder.in_dim != source_action_dim:
            raise ValueError(f"action_encoder takes {action_encoder.in_dim}-dimensional source actions, the "
                             f"source expert's are {source_action_dim}-dimensional")
        self.source_expert = source_expert
        self.decoder = decoder.eval()
        self.action_encoder = action_encoder.eval()
        self.reset(0)

    def reset(self, seeds) -> None:
        """Forget every episode's history (the seeds are not needed: the policy is deterministic)."""
        lstm = self.decoder.lstm
        shape = (lstm.num_layers, len(as_seeds(seeds)), lstm.hidden_size)
        # the history so far, (h, c) of the LSTM per episode: zeros are nn.LSTM's own initial state
        self._lstm_state = tuple(torch.zeros(shape, device=self.decoder.device) for _ in range(2))

    @torch.no_grad()
    def decode(self, observations, episodes) -> torch.Tensor:
        """Advance the histories of `episodes` [k] by their target observations [k, d_tar]; the
        decoded source states [k, d_src]. StateDecoder.forward, one step at a time (no dropout in eval mode)."""
        decoder = self.decoder
        obs = as_tensor(observations, decoder.device)
        check_last_dim("observation", obs, decoder.target_dim, ndims=(2,))
        rows = torch.as_tensor(np.asarray(episodes), dtype=torch.long, device=decoder.device)
        history = tuple(x[:, rows] for x in self._lstm_state)
        features, history = decoder.lstm(decoder.target_normalizer.normalize(obs)[:, None], history)
        for kept, new in zip(self._lstm_state, history):
            kept[:, rows] = new
        return decoder.source_normalizer.denormalize(decoder.head(features[:, -1]))

    @torch.no_grad()
    def act(self, observations, episodes) -> np.ndarray:
        source_states = self.decode(observations, episodes)
        source_actions = policy_actions(self.source_expert, source_states, deterministic=True)
        return self.action_encoder(source_actions.to(self.action_encoder.device)).cpu().numpy()
