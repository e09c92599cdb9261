"""The cross-domain MPC score on a fast path: imagine, decode and score candidates in one call.

Why this module exists: one control step of the paper's planner rolls m candidates through
the BC policy and the learned dynamics for h steps, decodes the imagined target trajectories
with the LSTM decoder and sums their source rewards. Through the models' modules every one of
the h steps pays for input checks, dtype/device conversions, normaliser arithmetic, padding
and transposes for the ensemble layout, on top of the matrix products. At m = 50 that
overhead is most of the step.

`Imagination` computes the same numbers with that overhead taken out once, at construction:

- each model gives its *inference form* (`inference(device)`: plain tensors, normalisers
  folded into the adjacent layers; `cdpc.models.normalizer` explains it);
- the rollout keeps the candidates in the ensemble's own layout [members, rows, ·] for the
  whole horizon (candidate i = row·M + member, i.e. member i mod M, exactly what
  `EnsembleDynamics.predict(member="spread")` does), so no step pads or transposes;
- the decoder runs once over the whole batch of trajectories, time-major, still in that
  layout; only the scores and returned tensors are put back into candidate order;
- the score is `cdpc.returns.decoded_source_return`, the return L_pref ranks by.

The decoder is CDPC's `StateDecoder` or a baseline's per-step state map (`cdpc.models.MLPMap`):
anything with `target_dim` and an `inference(device)` form, so every method's decoder is
scored by the same planner (Fig. 6). tests/test_imagination.py checks the numbers against
the composition of the modules themselves.

The weights are copied, not shared: after training a model further (or loading new
weights) call `refresh()`, or build a new `Imagination`. Everything runs under
`torch.no_grad()` on the models' device (CPU or CUDA), in float32, in the models' eval
semantics (no dropout).

Clamping: in `closed_loop` each action is clamped to [action_low, action_high] *before* the
dynamics sees it, so the imagined states are those of the returned actions and
`score(state, actions)` of the returned actions gives back the same scores. `score` itself
scores exactly the actions it is given (planners clamp their candidates before scoring).
"""

from __future__ import annotations

import torch

from cdpc.models import BCPolicy, EnsembleDynamics, MLPMap, StateDecoder
from cdpc.returns import SourceReward, decoded_source_return

Decoder = StateDecoder | MLPMap
Bound = float | list[float] | tuple[float, ...] | torch.Tensor


class Imagination:
    """Closed-loop candidates, open-loop scores and the nominal BC plan from one target state.

    - `closed_loop(state [d], noise [m, h, a])` -> (actions [m, h, a], target states
      [m, h+1, d], scores [m]): action_t = clamp(bc(s_t) + noise[:, t]), s_{t+1} = dynamics(s_t,
      action_t) with candidate i through member i mod M, scores the cross-domain return.
    - `score(state [d], actions [m, h, a])` -> scores [m]: the same return for given actions
      (a `cdpc.mpc.ScoreFn` for CEM/MPPI via `lambda actions: imagination.score(state, actions)`).
    - `nominal(state [d])` -> actions [h, a]: the noise-free closed-loop BC sequence.

    Each also takes E states [E, d] (and [E, m, h, a] sequences) and answers for all E episodes
    in one pass (lockstep evaluation, `cdpc.mpc.plan_lockstep`): the episodes' candidates sit
    side by side in the ensemble layout, so each gets what it would get alone, to float
    tolerance (batched products may sum in another order).

    Score = `decoded_source_return` of the decoded imagined trajectory (Σ_{t<h} γ^t
    r_src(x_t, 0, x_{t+1}); zero source actions: there is no action correspondence).
    """

    def __init__(self, bc: BCPolicy, dynamics: EnsembleDynamics, decoder: Decoder,
                 source_reward: SourceReward, source_action_dim: int, horizon: int, gamma: float,
                 action_low: Bound, action_high: Bound):
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if source_action_dim < 1:
            raise ValueError(f"source_action_dim must be >= 1, got {source_action_dim}")
        if not 0 < gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {gamma}")
        if (bc.state_dim, bc.action_dim) != (dynamics.state_dim, dynamics.action_dim):
            raise ValueError(f"bc maps {bc.state_dim} -> {bc.action_dim}, dynamics expects states of "
                             f"{dynamics.state_dim} and actions of {dynamics.action_dim}")
        if getattr(decoder, "target_dim", None) != dynamics.state_dim:
            raise ValueError(f"decoder reads target states of {decoder.target_dim}, "
                             f"dynamics has {dynamics.state_dim}")
        self.bc, self.dynamics, self.decoder = bc, dynamics, decoder
        self.source_reward = source_reward
        self.source_action_dim, self.horizon, self.gamma = int(source_action_dim), int(horizon), float(gamma)
        self.state_dim, self.action_dim, self.members = dynamics.state_dim, dynamics.action_dim, dynamics.members
        self._bounds = (action_low, action_high)
        self.refresh()

    # ------------------------------------------------------------------ public API

    @torch.no_grad()
    def refresh(self) -> None:
        """Read the models' current weights (call after they changed, e.g. more training)."""
        device = self.dynamics.device
        low, high = (torch.as_tensor(bound, dtype=torch.float32, device=device) for bound in self._bounds)
        if any(bound.ndim > 1 or bound.numel() not in (1, self.action_dim) for bound in (low, high)):
            raise ValueError(f"action_low and action_high must be scalars or of length {self.action_dim}")
        low, high = low.expand(self.action_dim).clone(), high.expand(self.action_dim).clone()
        if bool((low > high).any()):
            raise ValueError("action_low must be <= action_high everywhere")
        self.device, self.action_low, self.action_high = device, low, high
        self._bc = self.bc.inference(device)
        self._dynamics = self.dynamics.inference(device)
        self._nominal_dynamics = self._dynamics.first(1)  # a candidate's nominal plan is member 0's
        self._decode = self.decoder.inference(device)  # time-major [T, B, d_tar] -> [T, B, d_src]

    @torch.no_grad()
    def closed_loop(self, state: torch.Tensor, noise: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(actions [m, h, a], target states [m, h+1, d], scores [m]) of m noisy BC rollouts.

        Batched over episodes: states [E, d] and noise [E, m, h, a] give [E, m, ...] and scores
        [E, m], every episode's candidates in one pass.
        """
        states, single = self._check_states(state)
        m = self._check_sequences("noise", noise, states.shape[0], single)
        noise = self._to_layout(noise.to(self.device, torch.float32).reshape(-1, m, self.horizon, self.action_dim))
        actions, imagined = self._rollout(states, noise, closed_loop=True)
        scores = self._score_layout(imagined)
        out = self._from_layout(actions, m), self._from_layout(imagined, m), self._scores_from_layout(scores, m)
        return tuple(x[0] for x in out) if single else out

    @torch.no_grad()
    def score(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Cross-domain return [m] of the given action sequences [m, h, a] (open loop).

        Batched over episodes: states [E, d] and actions [E, m, h, a] give scores [E, m].
        """
        states, single = self._check_states(state)
        m = self._check_sequences("actions", actions, states.shape[0], single)
        actions = actions.to(self.device, torch.float32).reshape(-1, m, self.horizon, self.action_dim)
        _, imagined = self._rollout(states, self._to_layout(actions), closed_loop=False)
        scores = self._scores_from_layout(self._score_layout(imagined), m)
        return scores[0] if single else scores

    @torch.no_grad()
    def nominal(self, state: torch.Tensor) -> torch.Tensor:
        """The noise-free closed-loop BC sequence [h, a] from `state` [d] (clamped to the bounds);
        [E, h, a] from states [E, d]."""
        states, single = self._check_states(state)
        zero_noise = torch.zeros(self.horizon, 1, states.shape[0], self.action_dim, device=self.device)
        actions, _ = self._rollout(states, zero_noise, closed_loop=True, dynamics=self._nominal_dynamics)
        actions = actions[:, 0].transpose(0, 1)  # [h, 1, E, a] -> [E, h, a]
        return actions[0] if single else actions

    # ------------------------------------------------------------------ checks (once per call)

    def _check_states(self, state: torch.Tensor) -> tuple[torch.Tensor, bool]:
        """(states [E, d] on the device, whether one state [d] was given)."""
        if not isinstance(state, torch.Tensor) or state.ndim not in (1, 2) or state.shape[-1] != self.state_dim \
                or state.shape[0] < 1:
            shape = tuple(state.shape) if isinstance(state, torch.Tensor) else type(state).__name__
            raise ValueError(f"state must be a tensor of shape [{self.state_dim}] or [E, {self.state_dim}], "
                             f"got {shape}")
        single = state.ndim == 1
        return state.to(self.device, torch.float32).reshape(-1, self.state_dim), single

    def _check_sequences(self, name: str, x: torch.Tensor, episodes: int, single: bool) -> int:
        """The candidate count m of sequences [m, h, a] (one state) or [E, m, h, a] (E states)."""
        lead = () if single else (episodes,)
        if not isinstance(x, torch.Tensor) or x.ndim != 3 + len(lead) or x.shape[:len(lead)] != lead \
                or x.shape[len(lead)] < 1 or x.shape[len(lead) + 1:] != (self.horizon, self.action_dim):
            shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            expected = ", ".join(map(str, lead + ("m >= 1", self.horizon, self.action_dim)))
            raise ValueError(f"{name} must be a tensor of shape [{expected}], got {shape}")
        return x.shape[len(lead)]

    # ------------------------------------------------------------------ the ensemble layout

    def _to_layout(self, sequences: torch.Tensor) -> torch.Tensor:
        """[E, m, h, a] -> [h, M, E·rows, a]: episode e's candidate i = row·M + member sits in
        row e·rows + row of `member`, each episode's m padded with zeros to rows·M."""
        episodes, m, members = sequences.shape[0], sequences.shape[1], self.members
        rows = _rows(m, members)
        if rows * members != m:
            sequences = torch.cat([sequences, sequences.new_zeros(episodes, rows * members - m, *sequences.shape[2:])],
                                  dim=1)
        return (sequences.view(episodes, rows, members, self.horizon, -1).permute(3, 2, 0, 1, 4)
                .reshape(self.horizon, members, episodes * rows, -1).contiguous())  # what each step's bmm reads

    def _from_layout(self, x: torch.Tensor, m: int) -> torch.Tensor:
        """[T, M, E·rows, ·] -> [E, m, T, ·] in candidate order (drops the padding)."""
        steps, members = x.shape[0], x.shape[1]
        rows = _rows(m, members)
        episodes = x.shape[2] // rows
        return (x.view(steps, members, episodes, rows, -1).permute(2, 3, 1, 0, 4)
                .reshape(episodes, rows * members, steps, -1)[:, :m])

    def _scores_from_layout(self, scores: torch.Tensor, m: int) -> torch.Tensor:
        """[M, E·rows] -> [E, m]."""
        members = scores.shape[0]
        rows = _rows(m, members)
        return scores.view(members, -1, rows).permute(1, 2, 0).reshape(-1, rows * members)[:, :m]

    # ------------------------------------------------------------------ the computation

    def _rollout(self, start: torch.Tensor, inputs: torch.Tensor, closed_loop: bool,
                 dynamics=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Roll [h, M', E·rows, a] inputs (noise if closed_loop, else actions) from the E states `start`.

        Returns (actions [h, M', E·rows, a], states [h+1, M', E·rows, d]) under `dynamics` (M'
        members; default: the whole ensemble); row block e starts from start[e].
        """
        dynamics = self._dynamics if dynamics is None else dynamics
        states = torch.empty(self.horizon + 1, dynamics.members, inputs.shape[2], self.state_dim, device=self.device)
        states[0] = start.repeat_interleave(inputs.shape[2] // start.shape[0], dim=0)
        actions = torch.empty_like(inputs) if closed_loop else inputs
        for t in range(self.horizon):
            if closed_loop:
                torch.clamp(self._bc(states[t]).add_(inputs[t]), self.action_low, self.action_high, out=actions[t])
            dynamics.step(states[t], actions[t], out=states[t + 1])
        return actions, states

    def _score_layout(self, states: torch.Tensor) -> torch.Tensor:
        """Scores [M, rows] of trajectories [h+1, M, rows, d]: decode, then the decoded source return."""
        steps, members, rows, _ = states.shape
        source = self._decode(states.view(steps, members * rows, -1))  # time-major: what the LSTM reads
        returns = decoded_source_return(source.transpose(0, 1), self.source_reward, self.source_action_dim, self.gamma)
        return returns.view(members, rows)


def _rows(m: int, members: int) -> int:
    """Rows of the ensemble layout for m candidates: ceil(m / members), candidate i in row i // members."""
    return -(-m // members)
