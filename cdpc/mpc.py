"""Cross-domain MPC: planners over action sequences, and the agent that plans with them.

Why this module looks the way it does (DESIGN.md §1 "Inference", §2 "MPC"):
the paper plans in the *target* domain but scores plans with the *source* reward. At each
target step it imagines m action sequences of length h, rolls them through a learned target
dynamics model, decodes the imagined target trajectories into source states with φ⁻¹, scores
each by the source return of its decoded trajectory and executes the first action of the best.

The optimisers here never see dynamics, decoders or rewards: they see one function,

    ScoreFn: actions [N, h, a] -> scores [N]   (higher is better)

which scores a whole batch of action sequences in one call (mbrl-lib style), and the nominal
sequence to search around. The score has one home, `cdpc.imagination.Imagination`.

- `RandomShooting`: the paper's planner. Its candidates are either the nominal sequence plus
  Gaussian noise, or, given `propose`, the caller's candidates built from the planner's noise
  (the paper's: noisy BC actions through the learned dynamics, closed loop). Noise on the
  first action only, as the authors did, or on all of them.
- `CEM` and `MPPI`: refinements the paper names but never measured, warm-started from a nominal
  sequence (the BC policy's) and from the previous step's plan shifted by one step.

Every planner owns its seeded torch.Generator (a seed fixes its plans) and is built from the
params `mpc` section whole (`make_planner`); `CrossDomainMPC` is the agent that puts BC
proposal, learned dynamics, decoder and planner together.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch

from cdpc.config import NOISE_ON, PLANNERS, MPCParams
from cdpc.imagination import Imagination

ScoreFn = Callable[[torch.Tensor], torch.Tensor]
"""Scores a batch of action sequences: [N, h, a] -> [N], higher is better."""

Nominal = torch.Tensor | Callable[[], torch.Tensor]
"""The sequence [h, a] a planner searches around, or a function that computes it."""

Propose = Callable[[torch.Tensor], torch.Tensor]
"""Candidates built around the planner's noise: noise [m, h, a] -> action sequences [m, h, a]."""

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

    def plan(self, nominal: Nominal, score_fn: ScoreFn, propose: Propose | None = None) -> torch.Tensor:
        """The first action [a] of the best sequence found around `nominal` [h, a].

        nominal may be a function that computes it: a planner that doesn't search around it
        never pays for it. propose: see `RandomShooting`; the open-loop optimisers ignore it.
        """
        nominal = self._check_nominal(nominal() if callable(nominal) else nominal)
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

    Candidates come from Gaussian noise of std `noise_std`, on the first action only
    (`noise_on="first"`, the authors' choice) or on every action (`noise_on="all"`): added to
    the nominal sequence (open loop), or, given `propose`, turned into candidates by the caller
    (the paper's closed loop: action_t = BC(s_t) + noise_t through the learned dynamics, so
    later actions react to the perturbed states). The closed-loop noise is drawn on the CPU,
    so a seed gives the same candidates on any device. The candidates and their scores of the
    last call are kept in `last_candidates` and `last_scores` for inspection.
    No warm start: as in the paper, every step searches around the fresh nominal (BC) sequence.
    """

    warm_starts = False

    def __init__(self, horizon: int, samples: int, action_low: Bound, action_high: Bound, *, noise_std: float,
                 noise_on: str, seed: int):
        super().__init__(horizon, action_low, action_high, seed)
        _check_positive(samples=samples)
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        if noise_on not in NOISE_ON:
            raise ValueError(f"noise_on must be one of {', '.join(NOISE_ON)}, got {noise_on!r}")
        self.samples, self.noise_std, self.noise_on = int(samples), float(noise_std), noise_on
        self.last_candidates: torch.Tensor | None = None
        self.last_scores: torch.Tensor | None = None

    def plan(self, nominal: Nominal | None, score_fn: ScoreFn, propose: Propose | None = None) -> torch.Tensor:
        """First action of the best candidate: noise around `nominal`, or `propose(noise)`."""
        if propose is None:
            if nominal is None:
                raise ValueError("give a nominal sequence or propose")
            return super().plan(nominal, score_fn)
        if self.action_low.ndim != 1:
            raise ValueError("closed-loop candidates need per-dimension action bounds (they give the action size)")
        candidates = propose(self._sequence_noise((self.samples, self.horizon, self.action_low.shape[0]),
                                                  self.action_low))
        if not isinstance(candidates, torch.Tensor) or candidates.ndim != 3 \
                or candidates.shape[:2] != (self.samples, self.horizon):
            shape = tuple(candidates.shape) if isinstance(candidates, torch.Tensor) else type(candidates).__name__
            raise ValueError(f"propose must return [{self.samples}, {self.horizon}, action_dim], got {shape}")
        best = self._select(self._clamp(candidates.detach()), score_fn)
        self.last_plan = best
        return best[0].clone()

    def _optimise(self, init, nominal, score_fn):
        return self._select(self._clamp(init.unsqueeze(0) + self._sequence_noise((self.samples, *init.shape), init)),
                            score_fn)

    def _sequence_noise(self, shape: Sequence[int], like: torch.Tensor) -> torch.Tensor:
        """Gaussian noise [m, h, a] of std noise_std, zero after the first step if noise_on is 'first'."""
        noise = self._noise(shape, like) * self.noise_std
        if self.noise_on == "first":
            noise[:, 1:] = 0.0
        return noise

    def _select(self, candidates: torch.Tensor, score_fn: ScoreFn) -> torch.Tensor:
        scores = self._score(score_fn, candidates)
        self.last_candidates, self.last_scores = candidates, scores
        return candidates[scores.argmax()]


# ------------------------------------------------------------------ CEM and MPPI (the refinements)


class CEM(Planner):
    """Cross-entropy method over action sequences.

    Each iteration samples `samples` sequences from N(mean, std²) (clamped to the bounds), keeps
    the `elites` best, and moves mean and std towards the elites' with smoothing `alpha`
    (new = alpha·old + (1 − alpha)·elites'). The first iteration also scores the warm start and
    the nominal themselves, so the plan is never worse under the score than the BC sequence.
    Returns the first action of the best sequence scored in any iteration.
    """

    def __init__(self, horizon: int, samples: int, action_low: Bound, action_high: Bound, *, elites: int,
                 iterations: int, init_std: float, seed: int, alpha: float = 0.1):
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

    def __init__(self, horizon: int, samples: int, action_low: Bound, action_high: Bound, *, temperature: float,
                 noise_std: float, iterations: int, seed: int):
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


# ------------------------------------------------------------------ the agent


class CrossDomainMPC:
    """The agent of Fig. 3 / Alg. 2: plan in the target with learned models, score in the source.

    At each observation s_t: the BC policy proposes, the learned target dynamics imagine
    (candidate i through member i mod M), the decoder maps the imagined target trajectories
    to source states, and `planner` keeps the first action of the best-scored sequence: the
    decoded source return, undiscounted as in the authors' code (`cdpc.imagination`).

    With `RandomShooting`, the candidates are the paper's closed-loop ones: BC through the
    dynamics with the planner's Gaussian noise. CEM and MPPI search open-loop action sequences
    around the noise-free BC sequence instead. The imagination copies the models' weights,
    so build a new agent after changing them.
    Call as agent(obs) -> action (numpy); `reset(seed)` before each episode.
    """

    def __init__(self, planner: Planner, bc, dynamics, decoder, source_reward: Callable, source_action_dim: int):
        self.planner = planner
        self.device = dynamics.device
        self.imagination = Imagination(bc.eval(), dynamics.eval(), decoder.eval(), source_reward, source_action_dim,
                                       planner.horizon, 1.0, planner.action_low, planner.action_high)

    def reset(self, seed: int | None = None) -> None:
        self.planner.reset(seed)

    @torch.no_grad()
    def plan(self, state: torch.Tensor) -> torch.Tensor:
        """The action [a] to take at target state [d] (a torch tensor on the models' device)."""
        imagination = self.imagination
        imagined: dict[str, torch.Tensor] = {}

        def propose(noise: torch.Tensor) -> torch.Tensor:
            imagined["actions"], _, imagined["scores"] = imagination.closed_loop(state, noise)
            return imagined["actions"]

        def score(actions: torch.Tensor) -> torch.Tensor:
            # the proposal already scored exactly these (clamped) candidates: reuse, don't re-imagine
            if "actions" in imagined and torch.equal(actions, imagined["actions"]):
                return imagined["scores"]
            return imagination.score(state, actions)

        return self.planner.plan(lambda: imagination.nominal(state), score, propose)

    def __call__(self, observation) -> np.ndarray:
        state = torch.as_tensor(np.asarray(observation, dtype=np.float32), device=self.device)
        return self.plan(state).cpu().numpy()


def make_planner(name: str, settings: MPCParams, *, action_low: Bound, action_high: Bound, seed: int) -> Planner:
    """The planner `name` (random_shooting, the paper's; cem; mppi) with the params `mpc` section
    `settings` (config.MPCParams): the keys each reads are config.PLANNER_KEYS[name]."""
    p, bounds = settings, (action_low, action_high)
    if name == "random_shooting":
        return RandomShooting(p.horizon, p.samples, *bounds, noise_std=p.noise_std, noise_on=p.noise_on, seed=seed)
    if name == "cem":
        return CEM(p.horizon, p.samples, *bounds, elites=p.elites, iterations=p.iterations, init_std=p.init_std,
                   seed=seed)
    if name == "mppi":
        return MPPI(p.horizon, p.samples, *bounds, temperature=p.temperature, noise_std=p.init_std,
                    iterations=p.iterations, seed=seed)
    raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got {name!r}")


def cross_domain_agent(decoder, *, bc, dynamics, domains, settings: MPCParams, action_low: Bound, action_high: Bound, seed: int,
                       planner: str = "random_shooting") -> CrossDomainMPC:
    """The agent with `decoder` and the planner `planner` built from `settings` (params `mpc`).

    decoder: CDPC's `StateDecoder` or a baseline's target→source state map; domains: the
    `cdpc.envs.DomainPair` (its source reward and source action size score the plans).
    """
    return CrossDomainMPC(make_planner(planner, settings, action_low=action_low, action_high=action_high, seed=seed),
                          bc, dynamics, decoder, domains.source_reward, domains.source_act_dim)
