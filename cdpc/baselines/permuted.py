"""The "no CII" sanity check of DCC and CMD: a target that is the source with shuffled coordinates.

If the target is the source env with its observation coordinates permuted (and its action
coordinates permuted by another permutation), the correct correspondence is known exactly:
G(s_tar) = s_tar[argsort(permutation)]. A correspondence method that fails here fails
because of a bug or an optimisation problem, not because of the identifiability issue the
paper is about. `correspondence_error` measures how far a learned state map is from the
truth; `PermutedCheck` runs the whole check on a study env (e.g. Reacher), with positive
controls: the truth's loss against the learned maps', and training started near the truth.

Convention: target observation = source observation[obs_permutation], target action =
source action[action_permutation] (the env receives target actions and un-permutes them).

**Symmetries.** A map that is the truth composed with a symmetry of the source MDP is also a
correct answer. Reacher is mirror-symmetric about its base's x axis: (q, dq, target y,
fingertip−target y) ↦ their negatives keeps dynamics, reward and the initial-state
distribution, with actions negated. `reacher_mirror(n_joints)` gives that reflection as
signs on the observation; pass it in `symmetries` to measure the error modulo the mirror.
Reacher is also (nearly) invariant to turning the whole scene about the base; see
`reacher_symmetries` for the error modulo rotations and the mirror.
The mapped policy's return (`PermutedCheck.measure`'s `mapped_return`) does not depend on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import gymnasium as gym
import numpy as np
import torch

from cdpc.data import Episode, SourceDataset, TargetDataset, collect_episodes
from cdpc.data.arrays import flat_layout


class PermutedObservation(gym.Wrapper):
    """The wrapped env with observation coordinates permuted and action coordinates permuted."""

    def __init__(self, env: gym.Env, obs_permutation, action_permutation):
        super().__init__(env)
        self.obs_permutation = _check_permutation("obs_permutation", obs_permutation, env.observation_space.shape[0])
        self.action_permutation = _check_permutation("action_permutation", action_permutation,
                                                     env.action_space.shape[0])
        self._action_inverse = np.argsort(self.action_permutation)
        space, actions = env.observation_space, env.action_space
        self.observation_space = gym.spaces.Box(space.low[self.obs_permutation], space.high[self.obs_permutation],
                                                dtype=space.dtype)
        self.action_space = gym.spaces.Box(actions.low[self.action_permutation],
                                           actions.high[self.action_permutation], dtype=actions.dtype)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs[self.obs_permutation], info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action)[self._action_inverse])
        return obs[self.obs_permutation], reward, terminated, truncated, info


def _check_permutation(name: str, permutation, size: int) -> np.ndarray:
    permutation = np.asarray(permutation, dtype=np.int64)
    if permutation.shape != (size,) or not np.array_equal(np.sort(permutation), np.arange(size)):
        raise ValueError(f"{name} must be a permutation of range({size}), got {permutation.tolist()}")
    return permutation


def random_permutations(obs_dim: int, action_dim: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Non-identity observation and action permutations drawn from `seed` (identity: rolled by 1)."""
    rng = np.random.default_rng(seed)

    def draw(size: int) -> np.ndarray:
        permutation = rng.permutation(size)
        return np.roll(permutation, 1) if size > 1 and (permutation == np.arange(size)).all() else permutation

    return draw(obs_dim), draw(action_dim)


def _fields(episodes: Sequence[Episode], obs_permutation=None, action_permutation=None) -> dict:
    obs_index = slice(None) if obs_permutation is None else obs_permutation
    action_index = slice(None) if action_permutation is None else action_permutation
    return flat_layout({"observations": [e.observations[:, obs_index] for e in episodes],
                        "actions": [e.actions[:, action_index] for e in episodes],
                        "terminations": [e.terminations for e in episodes],
                        "truncations": [e.truncations for e in episodes]})


def source_dataset(episodes: Sequence[Episode], env_id: str) -> SourceDataset:
    """Collected source episodes as a SourceDataset (in memory)."""
    return SourceDataset(env_id=env_id, **_fields(episodes), metadata={"domain": "source"},
                         rewards=np.concatenate([e.rewards for e in episodes]),
                         behaviour=np.array([e.behaviour for e in episodes]))


def permuted_dataset(episodes: Sequence[Episode], obs_permutation, action_permutation,
                     env_id: str = "permuted") -> TargetDataset:
    """Source-domain episodes seen through `PermutedObservation`: the learner's view, no rewards.

    The same data as collecting in the wrapped env with the same behaviour.
    """
    obs_dim, action_dim = episodes[0].observations.shape[1], episodes[0].actions.shape[1]
    obs_permutation = _check_permutation("obs_permutation", obs_permutation, obs_dim)
    action_permutation = _check_permutation("action_permutation", action_permutation, action_dim)
    return TargetDataset(env_id=env_id, **_fields(episodes, obs_permutation, action_permutation))


def reacher_mirror(n_joints: int = 2) -> np.ndarray:
    """Signs [3n + 4] of Reacher's mirror about the x axis, in Reacher-v5's observation layout."""
    n = n_joints
    signs = np.ones(3 * n + 4)
    signs[n:2 * n] = -1  # sin q
    signs[2 * n + 1] = -1  # target y
    signs[2 * n + 2:3 * n + 2] = -1  # dq
    signs[3 * n + 3] = -1  # (fingertip - target) y
    return signs


def reacher_symmetries(n_joints: int = 2, angles: int = 72) -> list:
    """Reacher's rotations about the base (every 360/angles degrees), each with and without the mirror.

    Reacher has no gravity and a goal drawn uniformly from a disk, so turning the whole scene
    by θ (q_1 + θ, goal and fingertip−goal rotated by θ) keeps dynamics and reward; only the
    initial arm pose (q ≈ 0) is not rotation-invariant. A state map that is the truth
    composed with such a turn acts as well, so the Reacher check measures error modulo
    O(2) = rotations × mirror: pass these as `correspondence_error(..., symmetries=...)`.
    The identity (θ = 0, no mirror) is left out: the truth is always a candidate.
    """
    n = n_joints
    mirror = reacher_mirror(n)
    pairs = [(0, n), (2 * n, 2 * n + 1), (3 * n + 2, 3 * n + 3)]  # (cos q1, sin q1), goal xy, fingertip-goal xy

    def turned(theta: float, mirrored: bool):
        cos, sin = np.cos(theta), np.sin(theta)

        def apply(states: np.ndarray) -> np.ndarray:
            out = states * mirror if mirrored else states.copy()
            for x, y in pairs:
                out[:, x], out[:, y] = cos * out[:, x] - sin * out[:, y], sin * out[:, x] + cos * out[:, y]
            return out

        return apply

    thetas = 2 * np.pi * np.arange(angles) / angles
    return [turned(theta, mirrored) for theta in thetas for mirrored in (False, True) if theta or mirrored]


@torch.no_grad()
def correspondence_error(state_map, source_states, permutation, symmetries: Sequence = ()) -> float:
    """Normalised error of G on permuted source states: 0 = the truth, ~1 = no better than the mean.

    mean over coordinates of MSE(G(s[permutation])_i, s_i) / Var(s_i); coordinates constant in
    `source_states` (variance ~0) are left out. symmetries: sign vectors [d] or callables
    s → s′; the error is the smallest over the truth and the truth composed with each.
    """
    states = np.asarray(source_states, dtype=np.float64)
    permutation = _check_permutation("permutation", permutation, states.shape[1])
    mapped = state_map(torch.as_tensor(states[:, permutation], dtype=torch.float32)).cpu().numpy().astype(np.float64)
    variance = states.var(axis=0)
    varying = variance > 1e-12 * max(variance.max(), 1e-300)
    if not varying.any():
        raise ValueError("source_states are constant: the error is undefined")

    def error(truth: np.ndarray) -> float:
        return float((((mapped - truth) ** 2).mean(axis=0)[varying] / variance[varying]).mean())

    candidates = [states] + [symmetry(states) if callable(symmetry) else states * np.asarray(symmetry)
                             for symmetry in symmetries]
    return min(error(candidate) for candidate in candidates)


class PermutedCheck:
    """The no-CII check on a study env: its source data, a permuted copy as the target, F_src.

    Collects two independent datasets of the source env (seeds `seed` and `seed + 1`) of
    `transitions` steps with `expert_ratio` expert episodes: one is the source data, the
    other, seen through random permutations (`random_permutations(seed)`), the target data.
    Fits F_src (`fit_source_model`, `source_model_iterations` steps). Then:

    - `train(settings, out_dir, initial_maps=None)`: DCC or CMD (by the type of `settings`)
      from a random start, or from given maps;
    - `exact_maps()`: the true correspondence itself (index permutations, no network): is it
      a lower point of the objective than what training found?;
    - `truth_maps(hidden, action_hidden, swapped_pairs=())`: networks regressed onto the
      true correspondence, optionally with pairs of G's output coordinates swapped (a wrong
      correspondence near the truth) — a start for training: does DCC find the truth from there?;
    - `measure(state_map, target_action_map)`: the error modulo `symmetries`, per coordinate,
      and the return of H(π_src(G(s))) in the permuted env;
    - `objective(maps)`: the dynamics and action cycle terms over all target data;
    - `expert_return`: π_src in the source env on the same initial states.
    """

    EVALUATION_SEED = 10_000

    def __init__(self, source_id: str, source_expert, *, transitions: int, expert_ratio: float, seed: int,
                 source_model_iterations: int, eval_episodes: int = 10, symmetries: Sequence = (),
                 progress: bool = True):
        from cdpc.baselines.correspondence import fit_source_model
        from cdpc.experts import expert_policy

        self.source_id, self.source_expert, self.seed = source_id, source_expert, int(seed)
        self.eval_episodes, self.symmetries, self.progress = int(eval_episodes), list(symmetries), progress
        act = expert_policy(source_expert, deterministic=False, seed=seed)
        collected = [collect_episodes(source_id, act, transitions=transitions, expert_ratio=expert_ratio, seed=s,
                                      progress=progress) for s in (seed, seed + 1)]
        self.source = source_dataset(collected[0], source_id)
        self.obs_permutation, self.action_permutation = random_permutations(
            self.source.observations.shape[1], self.source.actions.shape[1], seed)
        self.target = permuted_dataset(collected[1], self.obs_permutation, self.action_permutation)
        self.true_states = np.concatenate([e.observations for e in collected[1]])  # the target's source states
        self.source_model = fit_source_model(self.source, iterations=source_model_iterations, seed=seed,
                                             progress=progress)
        self.expert_return = float(self._returns(expert_policy(source_expert, deterministic=True),
                                                 permuted=False).mean())

    def train(self, settings, out_dir: str | Path, initial_maps=None):
        from cdpc.baselines.cmd import train_cmd
        from cdpc.baselines.dcc import train_dcc
        from cdpc.config import CMDParams, DCCParams

        trainers = {DCCParams: train_dcc, CMDParams: train_cmd}
        if type(settings) not in trainers:
            raise TypeError(f"settings must be params dcc or cmd (DCCParams, CMDParams), got {type(settings).__name__}")
        return trainers[type(settings)](self.target, self.source, self.source_model, settings, seed=self.seed,
                                        out_dir=out_dir, progress=self.progress, initial_maps=initial_maps)

    def exact_maps(self) -> "ExactMaps":
        """G, P, H of the true correspondence, as index permutations (the known answer)."""
        return ExactMaps(state_map=Permutation(np.argsort(self.obs_permutation)),
                         source_action_map=Permutation(np.argsort(self.action_permutation)),
                         target_action_map=Permutation(self.action_permutation))

    def truth_maps(self, hidden: tuple[int, ...], action_hidden: tuple[int, ...], swapped_pairs: Sequence = (),
                   steps: int = 3000):
        """G, P, H (`correspondence.Maps`) fitted by regression to the exact correspondence.

        swapped_pairs: pairs (i, j) of source coordinates whose values G returns swapped.
        Uses the known permutations: a diagnostic, never a learner.
        """
        from cdpc.baselines.correspondence import action_bounds, new_maps

        maps = new_maps(self.target, self.source, tuple(hidden), tuple(action_hidden), self.seed)
        truth = self.true_states.copy()
        for i, j in swapped_pairs:
            truth[:, [i, j]] = truth[:, [j, i]]
        target_states = self.true_states[:, self.obs_permutation]
        generator = torch.Generator().manual_seed(self.seed)
        low, high = action_bounds(self.source)
        unit = torch.rand(20_000, len(low), generator=generator)
        source_actions = torch.as_tensor(low) + unit * torch.as_tensor(high - low)  # the source box
        target_actions = source_actions[:, self.action_permutation]
        for module, inputs, outputs in ((maps.state_map, target_states, truth),
                                        (maps.source_action_map, target_actions, source_actions),
                                        (maps.target_action_map, source_actions, target_actions)):
            _regress(module, torch.as_tensor(inputs, dtype=torch.float32),
                     torch.as_tensor(outputs, dtype=torch.float32), steps, generator)
        return maps

    @torch.no_grad()
    def measure(self, state_map, target_action_map) -> dict:
        from cdpc.baselines.correspondence import MappedSourcePolicy

        per_coordinate = coordinate_errors(state_map, self.true_states, self.obs_permutation, self.symmetries)
        policy = MappedSourcePolicy(self.source_expert, state_map, target_action_map)
        return {"correspondence_error": correspondence_error(state_map, self.true_states, self.obs_permutation,
                                                             self.symmetries),
                "per_coordinate_error": per_coordinate.tolist(),
                "mapped_return": float(self._returns(policy, permuted=True).mean())}

    @torch.no_grad()
    def objective(self, maps) -> dict:
        """DCC's dynamics and action cycle terms over every target transition.

        maps: anything with `state_map`, `source_action_map`, `target_action_map` (a training
        result or `correspondence.Maps`); the terms' scales are the data's, as in training.
        """
        from cdpc.baselines.correspondence import action_cycle_loss, dynamics_cycle_loss, new_maps, source_step

        with torch.random.fork_rng():  # only the data statistics of fresh maps are used
            scales = new_maps(self.target, self.source, (1,), (1,), self.seed)
        transitions = self.target.transitions
        states, actions, next_states = (torch.as_tensor(np.array(x), dtype=torch.float32) for x in
                                        (transitions.states, transitions.actions, transitions.next_states))
        source_actions = torch.as_tensor(np.array(self.source.actions), dtype=torch.float32)
        dynamics = dynamics_cycle_loss(source_step(self.source_model), maps.state_map(states),
                                       maps.source_action_map(actions), maps.state_map(next_states),
                                       scales.source_state_scale)
        cycle = action_cycle_loss(maps.source_action_map, maps.target_action_map, source_actions, actions,
                                  scales.source_action_scale, scales.target_action_scale)
        return {"dynamics_cycle": float(dynamics), "action_cycle": float(cycle)}

    def _returns(self, policy, permuted: bool) -> np.ndarray:
        from cdpc.envs import make_env
        from cdpc.rollouts import sequential_returns

        env = make_env(self.source_id)
        if permuted:
            env = PermutedObservation(env, self.obs_permutation, self.action_permutation)
        try:
            return sequential_returns(policy, env, range(self.EVALUATION_SEED, self.EVALUATION_SEED + self.eval_episodes))
        finally:
            env.close()


class Permutation(torch.nn.Module):
    """x [..., d] → x[..., index]: an exact correspondence between permuted coordinates."""

    def __init__(self, index):
        super().__init__()
        self.register_buffer("index", torch.as_tensor(np.asarray(index), dtype=torch.long))

    def forward(self, x) -> torch.Tensor:
        return torch.as_tensor(x, dtype=torch.float32)[..., self.index]


@dataclass
class ExactMaps:
    """The three maps of the true correspondence (what `PermutedCheck.objective` and `measure` take)."""

    state_map: Permutation
    source_action_map: Permutation
    target_action_map: Permutation


@torch.no_grad()
def coordinate_errors(state_map, source_states, permutation, symmetries: Sequence = ()) -> np.ndarray:
    """Per source coordinate, MSE / Var of G on permuted states, under the best candidate truth.

    The candidate (the truth, or the truth composed with a symmetry) is the one of the lowest
    mean error, as in `correspondence_error`; constant coordinates get NaN.
    """
    states = np.asarray(source_states, dtype=np.float64)
    permutation = _check_permutation("permutation", permutation, states.shape[1])
    mapped = state_map(torch.as_tensor(states[:, permutation], dtype=torch.float32)).cpu().numpy().astype(np.float64)
    variance = states.var(axis=0)
    varying = variance > 1e-12 * max(variance.max(), 1e-300)
    candidates = [states] + [symmetry(states) if callable(symmetry) else states * np.asarray(symmetry)
                             for symmetry in symmetries]
    errors = [np.where(varying, ((mapped - c) ** 2).mean(axis=0) / np.where(varying, variance, 1.0), np.nan)
              for c in candidates]
    return min(errors, key=lambda e: np.nanmean(e))


def _regress(module: torch.nn.Module, inputs: torch.Tensor, outputs: torch.Tensor, steps: int,
             generator: torch.Generator, batch_size: int = 256) -> None:
    """Fit `module` to (inputs, outputs) by MSE with Adam (the positive controls' exact maps)."""
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-3)
    module.train()
    for _ in range(steps):
        rows = torch.randint(len(inputs), (batch_size,), generator=generator)
        loss = ((module(inputs[rows]) - outputs[rows]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    module.eval()
