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

Lockstep: evaluation runs its episodes together (`cdpc.rollouts`), one planner per episode. A
planner's search is written as a generator in the ask/tell style of black-box optimisers: it
yields what it wants scored (`Ask`) and receives the scores, so `plan_lockstep` can gather
every episode's candidates into one call of a batched score, [E, N, h, a] -> [E, N]. Each
planner keeps its own seeded generator, so an episode's plans do not depend on the others.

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

import copy
from typing import Callable, Generator, Literal, NamedTuple, Sequence

import numpy as np
import torch

from cdpc.config import NOISE_ON, PLANNERS, MPCParams
from cdpc.imagination import Imagination
from cdpc.rollouts import LockstepPolicy, as_seeds

ScoreFn = Callable[[torch.Tensor], torch.Tensor]
"""Scores a batch of action sequences: [N, h, a] -> [N], higher is better."""

Nominal = torch.Tensor | Callable[[], torch.Tensor]
"""The sequence [h, a] a planner searches around, or a function that computes it."""

Propose = Callable[[torch.Tensor], torch.Tensor]
"""Candidates built around the planner's noise: noise [m, h, a] -> action sequences [m, h, a]."""

BatchScoreFn = Callable[[torch.Tensor], torch.Tensor]
"""Scores every episode's sequences at once: [E, N, h, a] -> [E, N] (a ScoreFn with a batch of episodes)."""

BatchPropose = Callable[[torch.Tensor], torch.Tensor]
"""Propose for every episode at once: noise [E, m, h, a] -> candidates [E, m, h, a]."""

Bound = float | Sequence[float] | torch.Tensor


class Ask(NamedTuple):
    """What a search asks for: `score` these candidates [N, h, a], or `propose` candidates
    [m, h, a] built from this noise (and receives them back, to clamp and then score)."""
    what: Literal["score", "propose"]
    tensor: torch.Tensor


Search = Generator[Ask, torch.Tensor, torch.Tensor]
"""A planner's search for one episode: yields Asks, is sent their answers, returns the best [h, a]."""


# ------------------------------------------------------------------ shared machinery


class Planner:
    """Common interface: `plan(nominal, score_fn) -> first action [a]`, `reset(seed)` and
    `fresh(seed)` (a copy for another episode); `search` and `needs_nominal` are what
    `plan_lockstep` drives.

    Subclasses implement `_optimise(init, nominal) -> Search` (asking for scores of batches of
    candidates, returning the best sequence [h, a]). The base class validates shapes, builds the
    warm start, clamps to the action bounds and keeps the last plan so the next control step can
    start from it shifted by one step.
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
            self._generators = {}  # a new dict: a planner copied by `fresh` never shares its streams

    def fresh(self, seed: int) -> "Planner":
        """A copy with the same settings, reset with `seed`: the planner of one more episode."""
        planner = copy.copy(self)
        planner.reset(seed)
        return planner

    def plan(self, nominal: Nominal | None, score_fn: ScoreFn, propose: Propose | None = None) -> torch.Tensor:
        """The first action [a] of the best sequence found around `nominal` [h, a].

        nominal may be a function that computes it: a planner that doesn't search around it
        never pays for it. propose: see `RandomShooting`; the open-loop optimisers ignore it.
        It is `plan_lockstep` with one episode.
        """
        def batch_nominal():
            value = nominal() if callable(nominal) else nominal
            return self._check_nominal(value)[None] if value is not None else None

        def batch_score(candidates):
            return self._checked_scores(score_fn(candidates[0]), candidates.shape[1])[None]

        batch_propose = None if propose is None else (lambda noise: self._checked_proposal(propose(noise[0]))[None])
        return plan_lockstep([self], batch_nominal, batch_score, batch_propose)[0]

    def needs_nominal(self, proposing: bool) -> bool:
        """Whether a search (with a caller's proposal, or not) reads the nominal sequence."""
        return True

    def search(self, nominal: torch.Tensor | None, proposing: bool) -> Search:
        """This step's search around `nominal` [h, a] (checked; None if not `needs_nominal`)."""
        return self._optimise(self._warm_start(nominal), nominal)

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

    @staticmethod
    def _checked_scores(scores, count: int, lead: tuple[int, ...] = ()) -> torch.Tensor:
        """`scores` if it is a tensor of shape [*lead, count], else a ValueError naming score_fn."""
        if not isinstance(scores, torch.Tensor) or scores.shape != (*lead, count):
            shape = tuple(scores.shape) if isinstance(scores, torch.Tensor) else type(scores).__name__
            expected = ", ".join(map(str, (*lead, count)))
            raise ValueError(f"score_fn must return a tensor of shape [{expected}], got {shape}")
        return scores

    def _checked_proposal(self, candidates, lead: tuple[int, ...] = ()) -> torch.Tensor:
        """`candidates` if they are [*lead, samples, horizon, a], else a ValueError naming propose."""
        expected = (*lead, self.samples, self.horizon)
        if not isinstance(candidates, torch.Tensor) or candidates.ndim != len(expected) + 1 \
                or candidates.shape[:-1] != expected:
            shape = tuple(candidates.shape) if isinstance(candidates, torch.Tensor) else type(candidates).__name__
            raise ValueError(f"propose must return [{', '.join(map(str, expected))}, action_dim], got {shape}")
        return candidates

    def _optimise(self, init: torch.Tensor, nominal: torch.Tensor) -> Search:
        raise NotImplementedError


def plan_lockstep(planners: Sequence[Planner], nominal, score: BatchScoreFn,
                  propose: BatchPropose | None = None) -> torch.Tensor:
    """The first actions [E, a] of E planners (one per episode, the same settings) planning together.

    nominal: the sequences [E, h, a] to search around, or a function computing them (called only
    if the planners read them); score: [E, N, h, a] -> [E, N]; propose: noise [E, m, h, a] ->
    candidates [E, m, h, a] (see `RandomShooting`). Every round of asks of the E searches is
    answered by one call of `score` (or `propose`): the batch the cores can fill.
    """
    settings = {(type(p).__name__, p.horizon, p.samples, getattr(p, "iterations", 1)) for p in planners}
    if len(settings) != 1:
        raise ValueError("plan_lockstep needs one or more planners of one kind with the same settings (one per "
                         f"episode), got {sorted(settings)}")
    proposing, count = propose is not None, len(planners)
    nominals = [None] * count
    if planners[0].needs_nominal(proposing):
        value = nominal() if callable(nominal) else nominal
        if value is None:
            raise ValueError("give a nominal sequence or propose")
        if not isinstance(value, torch.Tensor) or value.ndim != 3 or value.shape[0] != count:
            shape = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
            raise ValueError(f"nominal must be a tensor of shape [horizon, action_dim] per episode "
                             f"([{count}, horizon, action_dim] in all), got {shape}")
        nominals = [planner._check_nominal(sequence) for planner, sequence in zip(planners, value)]
    searches = [planner.search(sequence, proposing) for planner, sequence in zip(planners, nominals)]
    asks = [next(search) for search in searches]
    while True:
        batch = torch.stack([ask.tensor for ask in asks])
        if {ask.what for ask in asks} == {"propose"}:
            answers = planners[0]._checked_proposal(propose(batch), (count,))
        elif {ask.what for ask in asks} == {"score"}:
            scores = Planner._checked_scores(score(batch), batch.shape[1], (count,))
            # NaN scores (e.g. a diverged model rollout) must never win the argmax.
            answers = torch.nan_to_num(scores.detach().to(batch.dtype), nan=-torch.inf)
        else:
            raise RuntimeError("planners in lockstep asked for different things: they must share their settings")
        asks, best = [], []
        for search, answer in zip(searches, answers):
            try:
                asks.append(search.send(answer))
            except StopIteration as done:
                best.append(done.value)
        if best and asks:
            raise RuntimeError("planners in lockstep ended at different rounds: they must share their settings")
        if best:
            break
    for planner, sequence in zip(planners, best):
        planner.last_plan = sequence.detach()
    return torch.stack([sequence[0] for sequence in best])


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

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.last_candidates = self.last_scores = None  # a `fresh` copy keeps none of another episode's

    def needs_nominal(self, proposing: bool) -> bool:
        return not proposing

    def search(self, nominal: torch.Tensor | None, proposing: bool) -> Search:
        """Noise around `nominal`, or the caller's candidates built from the noise (`proposing`)."""
        if not proposing:
            return self._optimise(self._warm_start(nominal), nominal)
        if self.action_low.ndim != 1:
            raise ValueError("closed-loop candidates need per-dimension action bounds (they give the action size)")
        return self._closed_loop()

    def _closed_loop(self) -> Search:
        noise = self._sequence_noise((self.samples, self.horizon, self.action_low.shape[0]), self.action_low)
        candidates = yield Ask("propose", noise)
        return (yield from self._select(self._clamp(candidates.detach())))

    def _optimise(self, init, nominal):
        return self._select(self._clamp(init.unsqueeze(0) + self._sequence_noise((self.samples, *init.shape), init)))

    def _sequence_noise(self, shape: Sequence[int], like: torch.Tensor) -> torch.Tensor:
        """Gaussian noise [m, h, a] of std noise_std, zero after the first step if noise_on is 'first'."""
        noise = self._noise(shape, like) * self.noise_std
        if self.noise_on == "first":
            noise[:, 1:] = 0.0
        return noise

    def _select(self, candidates: torch.Tensor) -> Search:
        scores = yield Ask("score", candidates)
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

    def _optimise(self, init, nominal):
        mean = init
        std = torch.full_like(init, self.init_std)
        best, best_score = init, -torch.inf
        for iteration in range(self.iterations):
            candidates = self._clamp(mean + std * self._noise((self.samples, *init.shape), init))
            if iteration == 0:
                candidates[0], candidates[-1] = init, nominal  # samples >= 1; with 1, the nominal wins the slot
            scores = yield Ask("score", candidates)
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

    def _optimise(self, init, nominal):
        mean = init
        for iteration in range(self.iterations):
            candidates = self._clamp(mean + self.noise_std * self._noise((self.samples, *init.shape), init))
            if iteration == 0:
                candidates[0], candidates[-1] = init, nominal
            scores = yield Ask("score", candidates)
            weights = torch.softmax(scores / self.temperature, dim=0)
            if not torch.isfinite(weights).all():  # every score -inf: keep the mean
                continue
            mean = torch.einsum("n,nha->ha", weights, candidates)
        return mean


# ------------------------------------------------------------------ the agent


class CrossDomainMPC(LockstepPolicy):
    """The agent of Fig. 3 / Alg. 2: plan in the target with learned models, score in the source.

    At each observation s_t: the BC policy proposes, the learned target dynamics imagine
    (candidate i through member i mod M), the decoder maps the imagined target trajectories
    to source states, and the planner keeps the first action of the best-scored sequence: the
    decoded source return, undiscounted as in the authors' code (`cdpc.imagination`).

    With `RandomShooting`, the candidates are the paper's closed-loop ones: BC through the
    dynamics with the planner's Gaussian noise. CEM and MPPI search open-loop action sequences
    around the noise-free BC sequence instead. The imagination copies the models' weights,
    so build a new agent after changing them.

    A `cdpc.rollouts.LockstepPolicy`: `reset(seeds)` gives each episode its own planner (a copy of
    `planner` with that seed), and `act` plans every running episode in one batch
    (`plan_lockstep`). One episode: `reset(seed)`, then agent(obs) -> action (numpy).
    """

    def __init__(self, planner: Planner, bc, dynamics, decoder, source_reward: Callable, source_action_dim: int):
        self.planners = [planner]
        self.device = dynamics.device
        self.imagination = Imagination(bc.eval(), dynamics.eval(), decoder.eval(), source_reward, source_action_dim,
                                       planner.horizon, 1.0, planner.action_low, planner.action_high)

    @property
    def planner(self) -> Planner:
        """The planner of the first (or only) episode."""
        return self.planners[0]

    def reset(self, seeds: int | Sequence[int] | None = None) -> None:
        """Start episodes: one seed, or one per episode of a lockstep batch (None: keep the seed)."""
        if seeds is None:
            for planner in self.planners:
                planner.reset()
            return
        self.planners = [self.planners[0].fresh(seed) for seed in as_seeds(seeds)]

    @torch.no_grad()
    def plan(self, state: torch.Tensor, episodes: Sequence[int] | None = None) -> torch.Tensor:
        """The action [a] to take at target state [d] (a torch tensor on the models' device), or
        the actions [k, a] at the states [k, d] of the lockstep batch's `episodes` [k]."""
        single = state.ndim == 1
        states = state.reshape(-1, state.shape[-1])
        episodes = range(states.shape[0]) if episodes is None else episodes
        imagination = self.imagination
        imagined: dict[str, torch.Tensor] = {}

        def propose(noise: torch.Tensor) -> torch.Tensor:
            imagined["actions"], _, imagined["scores"] = imagination.closed_loop(states, noise)
            return imagined["actions"]

        def score(actions: torch.Tensor) -> torch.Tensor:
            # the proposal already scored exactly these (clamped) candidates: reuse, don't re-imagine
            if "actions" in imagined and torch.equal(actions, imagined["actions"]):
                return imagined["scores"]
            return imagination.score(states, actions)

        actions = plan_lockstep([self.planners[e] for e in episodes], lambda: imagination.nominal(states), score,
                                propose)
        return actions[0] if single else actions

    def act(self, observations: np.ndarray, episodes: np.ndarray) -> np.ndarray:
        states = torch.as_tensor(np.asarray(observations, dtype=np.float32), device=self.device)
        return self.plan(states, [int(e) for e in episodes]).cpu().numpy()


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
