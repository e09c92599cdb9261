"""App. F.1 / Table 3: how much CDPC's planner relies on its learned dynamics model.

The paper perturbs every state the dynamics model predicts with Gaussian noise of std α
times that dimension's range, and reports CDPC's return for several α beside SAC-Off-TR. The
paper takes the ranges from the MuJoCo documentation, where most of Reacher's are unbounded;
here a dimension's range is its max − min over D_tar's observations (the learner's view of
D_tar: states only, no rewards).

`NoisyDynamics` wraps the trained `EnsembleDynamics` for the planner (`cdpc.imagination`
reads a model through `inference(device)`): every imagined next state, of every candidate and
member, gets its noise. The noise comes from one seeded torch stream for all the episodes run
in lockstep, drawn on the CPU (the same numbers on any device), from a seed of its own
(`noise_seed`: the learning seed tagged, so it never coincides with a planner's stream). A run
is deterministic for a seed and α, but an episode's noise depends on which episodes run beside
it. With α = 0 no noise is drawn: the planner is exactly the evaluation's.
"""

from __future__ import annotations

import numpy as np
import torch

from cdpc.data import PaddedEpisodes
from cdpc.models import EnsembleDynamics
from cdpc.models.dynamics import DynamicsInference


def state_ranges(episodes: PaddedEpisodes) -> torch.Tensor:
    """Each target dimension's max − min over the states of D_tar's episodes [d]."""
    states = episodes.observations.flatten(0, 1)  # the padding repeats each episode's last state: no new extremes
    return states.amax(dim=0) - states.amin(dim=0)


class NoisyDynamics:
    """`dynamics` whose every predicted state gets N(0, std²) noise, std [d] per dimension."""

    def __init__(self, dynamics: EnsembleDynamics, std: torch.Tensor, seed: int):
        std = torch.as_tensor(std, dtype=torch.float32)
        if std.shape != (dynamics.state_dim,) or bool((std < 0).any()) or not bool(torch.isfinite(std).all()):
            raise ValueError(f"std must be {dynamics.state_dim} finite numbers >= 0, got {tuple(std.shape)}")
        self.dynamics, self.std, self.seed = dynamics, std, int(seed)
        self.state_dim, self.action_dim, self.members = dynamics.state_dim, dynamics.action_dim, dynamics.members

    @property
    def device(self) -> torch.device:
        return self.dynamics.device

    def eval(self) -> "NoisyDynamics":
        self.dynamics.eval()
        return self

    def inference(self, device: torch.device) -> "NoisyStep":
        generator = torch.Generator().manual_seed(noise_seed(self.seed))
        return NoisyStep(self.dynamics.inference(device), self.std.to(device), generator)


NOISE_TAG = 0x7AB1E3  # Table 3's stream: tagged so that it is no planner's (those are seeded by episode)


def noise_seed(seed: int) -> int:
    """The model noise's seed for learning seed `seed`, apart from every planner's seed."""
    return int(np.random.SeedSequence([int(seed), NOISE_TAG]).generate_state(1)[0])


class NoisyStep:
    """A `DynamicsInference` step followed by the noise (the planner's fast path)."""

    def __init__(self, exact: DynamicsInference, std: torch.Tensor, generator: torch.Generator):
        self.exact, self.std, self.generator = exact, std, generator
        self.members, self.noisy = exact.members, bool((std > 0).any())

    def first(self, members: int) -> "NoisyStep":
        return NoisyStep(self.exact.first(members), self.std, self.generator)  # the same stream

    def step(self, states: torch.Tensor, actions: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        next_states = self.exact.step(states, actions, out=out)
        if self.noisy:  # drawn on the CPU: the same noise on any device
            noise = torch.randn(next_states.shape, generator=self.generator).to(next_states.device)
            next_states.addcmul_(noise, self.std)
        return next_states
