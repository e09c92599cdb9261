"""Cross-domain MPC: planners over action sequences, and the cross-domain score they maximise.

Why this module looks the way it does (DESIGN.md §1 "Inference", §2 "MPC"):
the paper plans in the *target* domain but scores plans with the *source* reward. At each
target step it imagines m action sequences of length h, rolls them through a learned target
dynamics model, decodes the imagined target trajectories into source states with φ⁻¹, scores
each by the source return of its decoded trajectory and executes the first action of the best.

The optimisers here never see dynamics, decoders or rewards: they see one function,

    ScoreFn: actions [N, h, a] -> scores [N]   (higher is better)

which scores a whole batch of action sequences in one call (mbrl-lib style). This keeps the
planners small, testable on toy scores, and lets the same score drive three optimisers:

- `RandomShooting`: the paper's planner. Candidates are either the nominal sequence plus
  Gaussian noise (on the first action only, as the authors did, or on all of them), or sequences
  the caller samples itself (`sample_sequences`, e.g. `closed_loop_proposal`: noisy first BC
  action, then the BC policy through the learned dynamics, as in the authors' code).
- `CEM` and `MPPI`: refinements the paper names but never measured, warm-started from a nominal
  sequence (the BC policy's) and from the previous step's plan shifted by one step.

`CrossDomainMPC` is the agent that puts it together (BC proposal, learned dynamics, decoder,
planner), on the fast path of `cdpc.imagination`; `make_planner` builds a planner by name.

Everything is batched in torch: the only Python loops are over optimiser iterations (and, in
`closed_loop_proposal`, over the h time steps). Tensors live on the nominal's device; every
planner owns a seeded torch.Generator so a seed fixes its plans.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch

from cdpc.imagination import Imagination

ScoreFn = Callable[[torch.Tensor], torch.Tensor]
"""Scores a batch of action sequences: [N, h, a] -> [N], higher is better."""

Bound = float | Sequence[float] | torch.Tensor


# ------------------------------------------------------------------ shared machinery


class Planner:
    """Common interface: `plan(nominal, score_fn) -> first action [a]` and `reset()`.

    Subclasses implement `_optimise(init, nominal, score_fn) -> best sequence [h, a]`. The base
    class validates shapes, builds the warm start, clamps to the action bounds and keeps the
    last plan so the next control step can start from it shifted by one step.
    """

    warm_starts = True
    """Whether `plan` starts from the previous plan shifted one step (else from `nominal`)."""

    def __init__(self, horizon: int, action_low: Bound, action_high: Bound, seed: int = 0):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.horizon = int(horizon)
        self.action_low = torch.as_tensor(action_low, dtype=torch.float32)
        self.action_high = torch.as_tensor(action_high, dtype=torch.float32)
        if self.action_low.shape != self.action_high.shape or self.action_low.ndim > 1:
            raise ValueError(
                "action_low and action_high must be scalars or 1-d with the same shape, got "
                f"{tuple(self.action_low.shape)} and {tuple(self.action_high.shape)}"
            )
        if bool((self.action_low > self.action_high).any()):
            raise ValueError("action_low must be <= action_high everywhere")
        self.seed = int(seed)
        self._generators: dict[torch.device, torch.Generator] = {}
        self.last_plan: torch.Tensor | None = None

    # -- public API

    def reset(self, seed: int | None = None) -> None:
        """Forget the previous plan (call at episode start); optionally re-seed the noise."""
        self.last_plan = None
        if seed is not None:
            self.seed = int(seed)
            self._generators.clear()

    def plan(self, nominal: torch.Tensor, score_fn: ScoreFn) -> torch.Tensor:
        """The first action [a] of the best sequence found around `nominal` [h, a]."""
        nominal = self._check_nominal(nominal)
        best = self._optimise(self._warm_start(nominal), nominal, score_fn)
        self.last_plan = best.detach()
        return best[0].clone()

    # -- helpers for subclasses

    def _generator(self, device: torch.device) -> torch.Generator:
        """One seeded generator per device, created on first use (CUDA needs its own)."""
        if device not in self._generators:
            self._generators[device] = torch.Generator(device=device).manual_seed(self.seed)
        return self._generators[device]

    def _noise(self, shape: Sequence[int], like: torch.Tensor) -> torch.Tensor:
        return torch.randn(tuple(shape), generator=self._generator(like.device), device=like.device,
                           dtype=like.dtype)

    def _bounds(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return (self.action_low.to(like.device, like.dtype), self.action_high.to(like.device, like.dtype))

    def _clamp(self, actions: torch.Tensor) -> torch.Tensor:
        low, high = self._bounds(actions)
        return torch.maximum(torch.minimum(actions, high), low)

    def _check_nominal(self, nominal: torch.Tensor) -> torch.Tensor:
        if not isinstance(nominal, torch.Tensor) or nominal.ndim != 2:
            shape = tuple(nominal.shape) if isinstance(nominal, torch.Tensor) else type(nominal).__name__
            raise ValueError(f"nominal must be a tensor of shape [horizon, action_dim], got {shape}")
        if nominal.shape[0] != self.horizon:
            raise ValueError(f"nominal has {nominal.shape[0]} steps, the planner's horizon is {self.horizon}")
        if self.action_low.ndim == 1 and self.action_low.shape[0] != nominal.shape[1]:
            raise ValueError(
                f"nominal has action dim {nominal.shape[1]}, the bounds have {self.action_low.shape[0]}"
            )
        if not nominal.is_floating_point():
            nominal = nominal.float()
        return self._clamp(nominal.detach())

    def _warm_start(self, nominal: torch.Tensor) -> torch.Tensor:
        """The previous plan shifted one step (its last step taken from `nominal`), else `nominal`.

        Why both: the previous plan carries what the optimiser learnt last step; the nominal
        (BC) sequence fills the step the previous plan never covered, and starts episodes.
        """
        previous = self.last_plan
        if not self.warm_starts or previous is None or previous.shape != nominal.shape or previous.device != nominal.device:
            return nominal.clone()
        return torch.cat([previous[1:].to(nominal.dtype), nominal[-1:]], dim=0)

    def _score(self, score_fn: ScoreFn, candidates: torch.Tensor) -> torch.Tensor:
        """Call `score_fn` once on the whole batch and check it returned one score per sequence."""
        scores = score_fn(candidates)
        if not isinstance(scores, torch.Tensor) or scores.shape != (candidates.shape[0],):
            shape = tuple(scores.shape) if isinstance(scores, torch.Tensor) else type(scores).__name__
            raise ValueError(f"score_fn must return a tensor of shape [{candidates.shape[0]}], got {shape}")
        # NaN scores (e.g. a diverged model rollout) must never win the argmax.
        return torch.nan_to_num(scores.detach().to(candidates.dtype), nan=-torch.inf)

    def _optimise(self, init: torch.Tensor, nominal: torch.Tensor, score_fn: ScoreFn) -> torch.Tensor:
        raise NotImplementedError


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value}")


# ------------------------------------------------------------------ random shooting (the paper's)


class RandomShooting(Planner):
    """Score `samples` candidate sequences once; execute the first action of the best.

    Candidates are `init` plus Gaussian noise of std `noise_std`, either on the first action
    only (`noise_on="first"`, the authors' choice with std 0.01: it barely searches) or on every
    action (`noise_on="all"`). A caller that samples its own candidates (closed-loop BC through
    the dynamics) passes `sample_sequences` to `plan` instead. The candidates and their scores
    of the last call are kept in `last_candidates` and `last_scores` for inspection.
    No warm start: as in the paper, every step searches around the fresh nominal (BC) sequence.
    """

    warm_starts = False

    def __init__(self, horizon: int = 20, samples: int = 50, action_low: Bound = -1.0,
                 action_high: Bound = 1.0, noise_std: float = 0.01, noise_on: str = "first",
                 seed: int = 0):
        super().__init__(horizon, action_low, action_high, seed)
        _check_positive(samples=samples)
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        if noise_on not in ("first", "all"):
            raise ValueError(f"noise_on must be 'first' or 'all', got {noise_on!r}")
        self.samples, self.noise_std, self.noise_on = int(samples), float(noise_std), noise_on
        self.last_candidates: torch.Tensor | None = None
        self.last_scores: torch.Tensor | None = None

    def plan(self, nominal: torch.Tensor | None, score_fn: ScoreFn,
             sample_sequences: Callable[[int], torch.Tensor] | None = None) -> torch.Tensor:
        """First action of the best candidate: noise around `nominal`, or `sample_sequences(samples)`."""
        if sample_sequences is None:
            if nominal is None:
                raise ValueError("give a nominal sequence or sample_sequences")
            return super().plan(nominal, score_fn)
        candidates = sample_sequences(self.samples)
        if not isinstance(candidates, torch.Tensor) or candidates.shape[:2] != (self.samples, self.horizon) \
                or candidates.ndim != 3:
            shape = tuple(candidates.shape) if isinstance(candidates, torch.Tensor) else type(candidates).__name__
            raise ValueError(f"sample_sequences must return [{self.samples}, {self.horizon}, action_dim], got {shape}")
        best = self._select(self._clamp(candidates.detach()), score_fn)
        self.last_plan = best
        return best[0].clone()

    def _optimise(self, init, nominal, score_fn):
        noise = self._noise((self.samples, *init.shape), init) * self.noise_std
        if self.noise_on == "first":
            noise[:, 1:] = 0.0
        return self._select(self._clamp(init.unsqueeze(0) + noise), score_fn)

    def _select(self, candidates: torch.Tensor, score_fn: ScoreFn) -> torch.Tensor:
        scores = self._score(score_fn, candidates)
        self.last_candidates, self.last_scores = candidates, scores
        return candidates[scores.argmax()]


def closed_loop_proposal(
    state: torch.Tensor, policy: Callable[[torch.Tensor], torch.Tensor],
    step: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], horizon: int,
    noise_std: float = 0.01, noise_on: str = "first", generator: torch.Generator | None = None,
) -> Callable[[int], torch.Tensor]:
    """`sample_sequences(n)` for `RandomShooting.plan`: the paper's candidates.

    Each of the n candidates starts at `state` [d]; at every step the action is
    policy(current states [n, d]) -> [n, a] plus Gaussian noise (first step only, or all
    steps), and `step(states [n, d], actions [n, a]) -> next states [n, d]` (the learned
    dynamics) advances it. Unlike open-loop noise, later actions react to the perturbed states.
    The loop runs over the h time steps, never over the n candidates.

    Sampling already rolls the candidates through the dynamics, so the returned function also
    has `.rollout(state, actions)`: a drop-in for the dynamics rollout of `cross_domain_score`
    that hands back the target states [n, h+1, d] of the last sample when asked for exactly
    those actions from exactly this state, and calls `.fallback` (set it; default: roll with
    `step`) otherwise, e.g. when the planner clamped some actions. It saves one model rollout.
    """
    if noise_on not in ("first", "all"):
        raise ValueError(f"noise_on must be 'first' or 'all', got {noise_on!r}")
    if state.ndim != 1:
        raise ValueError(f"state must have shape [state_dim], got {tuple(state.shape)}")
    state = state.detach()
    def sample_sequences(n: int) -> torch.Tensor:
        states = [state.expand(n, -1)]
        actions = []
        with torch.no_grad():
            for t in range(horizon):
                action = policy(states[-1])
                if noise_std > 0 and (t == 0 or noise_on == "all"):
                    action = action + noise_std * torch.randn(
                        action.shape, generator=generator, device=action.device, dtype=action.dtype)
                actions.append(action)
                states.append(step(states[-1], action))
        sample_sequences.last = (torch.stack(actions, dim=1), torch.stack(states, dim=1))
        return sample_sequences.last[0]

    def rollout(start: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        if sample_sequences.last is not None:
            cached_actions, cached_states = sample_sequences.last
            if start is state or torch.equal(start, state):
                if cached_actions.shape == actions.shape and torch.equal(cached_actions, actions):
                    return cached_states
        return sample_sequences.fallback(start, actions)

    sample_sequences.last = None
    sample_sequences.fallback = rollout_with(step)
    sample_sequences.rollout = rollout
    return sample_sequences


# ------------------------------------------------------------------ CEM and MPPI (the refinements)


class CEM(Planner):
    """Cross-entropy method over action sequences.

    Each iteration samples `samples` sequences from N(mean, std²) (clamped to the bounds), keeps
    the `elites` best, and moves mean and std towards the elites' with smoothing `alpha`
    (new = alpha·old + (1 − alpha)·elites'). The first iteration also scores the warm start and
    the nominal themselves, so the plan is never worse under the score than the BC sequence.
    Returns the first action of the best sequence scored in any iteration.
    """

    def __init__(self, horizon: int = 20, samples: int = 50, elites: int = 5, iterations: int = 5,
                 alpha: float = 0.1, init_std: float = 0.5, action_low: Bound = -1.0,
                 action_high: Bound = 1.0, seed: int = 0):
        super().__init__(horizon, action_low, action_high, seed)
        _check_positive(samples=samples, elites=elites, iterations=iterations, init_std=init_std)
        if elites > samples:
            raise ValueError(f"elites ({elites}) must be <= samples ({samples})")
        if not 0 <= alpha < 1:
            raise ValueError(f"alpha must be in [0, 1), got {alpha}")
        self.samples, self.elites, self.iterations = int(samples), int(elites), int(iterations)
        self.alpha, self.init_std = float(alpha), float(init_std)

    def _optimise(self, init, nominal, score_fn):
        mean = init
        std = torch.full_like(init, self.init_std)
        best, best_score = init, -torch.inf
        for iteration in range(self.iterations):
            candidates = self._clamp(mean + std * self._noise((self.samples, *init.shape), init))
            if iteration == 0:
                candidates[0], candidates[-1] = init, nominal  # samples >= 1; with 1, the nominal wins the slot
            scores = self._score(score_fn, candidates)
            top_scores, top = scores.topk(self.elites)
            if top_scores[0] > best_score:
                best, best_score = candidates[top[0]], top_scores[0]
            elite = candidates[top]
            mean = self.alpha * mean + (1 - self.alpha) * elite.mean(0)
            std = self.alpha * std + (1 - self.alpha) * elite.std(0, unbiased=False)
        return best


class MPPI(Planner):
    """Model-predictive path integral control: reward-weighted averaging of noisy sequences.

    Each iteration samples `samples` sequences mean + noise_std·ε (clamped), weights them by
    softmax(score / temperature) and sets the mean to the weighted average. The first iteration
    also scores the warm start and the nominal. Returns the first action of the final mean
    (an average, not a scored sample: the paper's "reward-weighted refinement").
    """

    def __init__(self, horizon: int = 20, samples: int = 50, temperature: float = 1.0,
                 noise_std: float = 0.5, iterations: int = 5, action_low: Bound = -1.0,
                 action_high: Bound = 1.0, seed: int = 0):
        super().__init__(horizon, action_low, action_high, seed)
        _check_positive(samples=samples, temperature=temperature, noise_std=noise_std, iterations=iterations)
        self.samples, self.iterations = int(samples), int(iterations)
        self.temperature, self.noise_std = float(temperature), float(noise_std)

    def _optimise(self, init, nominal, score_fn):
        mean = init
        for iteration in range(self.iterations):
            candidates = self._clamp(mean + self.noise_std * self._noise((self.samples, *init.shape), init))
            if iteration == 0:
                candidates[0], candidates[-1] = init, nominal
            scores = self._score(score_fn, candidates)
            weights = torch.softmax(scores / self.temperature, dim=0)
            if not torch.isfinite(weights).all():  # every score -inf: keep the mean
                continue
            mean = torch.einsum("n,nha->ha", weights, candidates)
        return mean


# ------------------------------------------------------------------ the cross-domain score


def cross_domain_score(
    state: torch.Tensor,
    rollout: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    decode: Callable[[torch.Tensor], torch.Tensor],
    source_reward: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor],
    source_action_dim: int,
    gamma: float = 1.0,
) -> ScoreFn:
    """The ScoreFn of the paper at target state `state`: source return of decoded imagined rollouts.

    - rollout(state [d_tar], actions [N, h, a]) -> target states [N, h+1, d_tar] (learned
      dynamics, state first);
    - decode(target_traj [N, h+1, d_tar]) -> source states [N, h+1, d_src] (φ⁻¹);
    - source_reward(states, actions, next_states) -> [N, h], e.g. cdpc.envs.source_rewards.

    Score = Σ_t γ^t r_src(x_t, 0, x_{t+1}); γ = 1 is the authors' undiscounted return.
    Source actions do not exist in the cross-domain setting (no action correspondence), so the
    reward gets zero actions of `source_action_dim`: its control-cost term (−|a|² on Reacher,
    −0.1|a|² on HalfCheetah) is dropped and only the state terms rank the plans. That is a
    choice of this project, documented here; a decoded-action variant would need φ for actions.
    Runs under torch.no_grad(): planning needs no gradients.
    """
    if source_action_dim < 1:
        raise ValueError(f"source_action_dim must be >= 1, got {source_action_dim}")
    if not 0 < gamma <= 1:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")

    def score(actions: torch.Tensor) -> torch.Tensor:
        if actions.ndim != 3:
            raise ValueError(f"actions must have shape [N, h, action_dim], got {tuple(actions.shape)}")
        n, h = actions.shape[:2]
        with torch.no_grad():
            target = rollout(state, actions)
            if target.ndim != 3 or target.shape[:2] != (n, h + 1):
                raise ValueError(f"rollout must return [{n}, {h + 1}, d_tar], got {tuple(target.shape)}")
            source = decode(target)
            if source.ndim != 3 or source.shape[:2] != (n, h + 1):
                raise ValueError(f"decode must return [{n}, {h + 1}, d_src], got {tuple(source.shape)}")
            zero_actions = source.new_zeros(n, h, source_action_dim)
            rewards = source_reward(source[:, :-1], zero_actions, source[:, 1:])
            if rewards.shape != (n, h):
                raise ValueError(f"source_reward must return [{n}, {h}], got {tuple(rewards.shape)}")
            discounts = gamma ** torch.arange(h, device=rewards.device, dtype=rewards.dtype)
            return (rewards * discounts).sum(-1)

    return score


# ------------------------------------------------------------------ the agent


def rollout_with(step: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]):
    """rollout(state [d], actions [N, h, a]) -> states [N, h+1, d] by repeated `step` (open loop)."""

    def rollout(state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        states = [state.expand(actions.shape[0], -1)]
        for t in range(actions.shape[1]):
            states.append(step(states[-1], actions[:, t]))
        return torch.stack(states, dim=1)

    return rollout


class CrossDomainMPC:
    """The agent of Fig. 3 / Alg. 2: plan in the target with learned models, score in the source.

    At each observation s_t: the BC policy proposes, the learned target dynamics imagine
    (candidate i through member i mod M), the decoder maps the imagined target trajectories
    to source states, and `planner` keeps the first action of the best-scored sequence
    (source return of the decoded trajectory, as `cross_domain_score` defines it).

    With `RandomShooting`, the candidates are the paper's closed-loop ones: BC through the
    dynamics with Gaussian noise (`noise_std`, on the first or on all actions). CEM and MPPI
    search open-loop action sequences around the noise-free BC sequence instead.
    The imagination runs on `cdpc.imagination.Imagination`'s fast path (the same numbers as
    `closed_loop_proposal` + `cross_domain_score`, a test checks it); it copies the models'
    weights, so build a new agent after changing them.
    Call as agent(obs) -> action (numpy); `reset(seed)` before each episode.
    """

    def __init__(self, planner: Planner, bc, dynamics, decoder, source_reward: Callable, source_action_dim: int,
                 *, noise_std: float = 0.01, noise_on: str = "first", gamma: float = 1.0):
        if noise_on not in ("first", "all"):
            raise ValueError(f"noise_on must be 'first' or 'all', got {noise_on!r}")
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        self.planner = planner
        self.noise_std, self.noise_on = float(noise_std), noise_on
        self.device = dynamics.device
        self.action_dim = bc.action_dim
        self.imagination = Imagination(bc.eval(), dynamics.eval(), decoder.eval(), source_reward, source_action_dim,
                                       planner.horizon, gamma, planner.action_low, planner.action_high)

    def reset(self, seed: int | None = None) -> None:
        self.planner.reset(seed)

    @torch.no_grad()
    def plan(self, state: torch.Tensor) -> torch.Tensor:
        """The action [a] to take at target state [d] (a torch tensor on the models' device)."""
        imagination, horizon = self.imagination, self.planner.horizon
        if not isinstance(self.planner, RandomShooting):
            return self.planner.plan(imagination.nominal(state), lambda actions: imagination.score(state, actions))

        generator = self.planner._generator(state.device)
        sampled: dict[str, torch.Tensor] = {}

        def sample_sequences(n: int) -> torch.Tensor:
            noise = self.noise_std * torch.randn((n, horizon, self.action_dim), generator=generator,
                                                 device=state.device)
            if self.noise_on == "first":
                noise[:, 1:] = 0.0
            sampled["actions"], _, sampled["scores"] = imagination.closed_loop(state, noise)
            return sampled["actions"]

        def score(actions: torch.Tensor) -> torch.Tensor:
            # sampling already scored exactly these (clamped) candidates: reuse, don't re-imagine
            if torch.equal(actions, sampled["actions"]):
                return sampled["scores"]
            return imagination.score(state, actions)

        return self.planner.plan(None, score, sample_sequences=sample_sequences)

    def __call__(self, observation) -> np.ndarray:
        state = torch.as_tensor(np.asarray(observation, dtype=np.float32), device=self.device)
        return self.plan(state).cpu().numpy()


PLANNERS = ("random_shooting", "cem", "mppi")


def make_planner(name: str, *, horizon: int, samples: int, action_low: Bound, action_high: Bound, seed: int,
                 iterations: int = 3, elites: int = 5, init_std: float = 0.3, temperature: float = 1.0) -> Planner:
    """A planner by name (params `mpc`): random_shooting (the paper's), cem or mppi."""
    if name == "random_shooting":
        return RandomShooting(horizon, samples, action_low, action_high, seed=seed)
    if name == "cem":
        return CEM(horizon, samples, elites=elites, iterations=iterations, init_std=init_std,
                   action_low=action_low, action_high=action_high, seed=seed)
    if name == "mppi":
        return MPPI(horizon, samples, temperature=temperature, noise_std=init_std, iterations=iterations,
                    action_low=action_low, action_high=action_high, seed=seed)
    raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got {name!r}")


def cross_domain_agent(decoder, *, bc, dynamics, domains, settings, action_low: Bound, action_high: Bound, seed: int,
                       planner: str = "random_shooting") -> CrossDomainMPC:
    """The agent with `decoder` and a planner configured by `settings` (params `mpc`).

    decoder: CDPC's `StateDecoder` or any target→source state map (a baseline's); domains: the
    `cdpc.envs.DomainPair` (its source reward and source action size score the plans).
    """
    p = settings
    return CrossDomainMPC(
        make_planner(planner, horizon=p.horizon, samples=p.samples, action_low=action_low, action_high=action_high,
                     seed=seed, iterations=p.iterations, elites=p.elites, init_std=p.init_std,
                     temperature=p.temperature),
        bc, dynamics, decoder, domains.source_reward, domains.source_act_dim, noise_std=p.noise_std, noise_on=p.noise_on)
