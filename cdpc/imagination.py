"""The cross-domain MPC score on a fast path: imagine, decode and score candidates in one call.

Why this module exists: one control step of the paper's planner rolls m candidates through
the BC policy and the learned dynamics for h steps, decodes the imagined target trajectories
with the LSTM decoder and sums their source rewards. Composed from the public models
(`cdpc.mpc.closed_loop_proposal` + `cdpc.mpc.cross_domain_score` with
`EnsembleDynamics.predict(member="spread")`) every one of the h steps pays for input checks,
dtype/device conversions, normaliser arithmetic, padding and transposes for the ensemble
layout, on top of the matrix products. At m = 50 that overhead is most of the step.

`Imagination` computes the same numbers with that overhead taken out once, at construction:

- the weights are read out of the models into plain tensors, with every normaliser folded
  into the adjacent layer (input normalisers into the first layer's weights and bias, the
  dynamics' delta de-normaliser into its last layer, the decoder's source de-normaliser into
  its last head layer) and the BC output rescaling reduced to one multiply-add;
- the rollout keeps the candidates in the ensemble's own layout [members, rows, ·] for the
  whole horizon (candidate i = row·M + member, i.e. member i mod M, exactly what
  `predict(member="spread")` does), so no step pads or transposes;
- the decoder's LSTM runs once over the whole batch of trajectories (`torch._VF.lstm`, the
  kernel behind `nn.LSTM`), still in that layout; only the scores and returned tensors are
  put back into candidate order.

The decoder may also be any other module that maps target trajectories [B, T, d_tar] to
source states [B, T, d_src] and names its `target_dim` — the baselines' per-step state maps
(`cdpc.models.MLPMap`), so every method's decoder is scored by the same planner (Fig. 6).
Those are called as they are, on the same layout, without the weight read-out.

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

from typing import Callable

import torch
import torch.nn.functional as F

from cdpc.models import BCPolicy, EnsembleDynamics, EnsembleLinear, StateDecoder

Decoder = StateDecoder | Callable[[torch.Tensor], torch.Tensor]

SourceReward = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
Bound = float | list[float] | tuple[float, ...] | torch.Tensor


class Imagination:
    """Closed-loop candidates, open-loop scores and the nominal BC plan from one target state.

    - `closed_loop(state [d], noise [m, h, a])` -> (actions [m, h, a], target states
      [m, h+1, d], scores [m]): action_t = clamp(bc(s_t) + noise[:, t]), s_{t+1} = dynamics(s_t,
      action_t) with candidate i through member i mod M, scores the cross-domain return.
    - `score(state [d], actions [m, h, a])` -> scores [m]: the same return for given actions
      (a `cdpc.mpc.ScoreFn` for CEM/MPPI via `lambda actions: imagination.score(state, actions)`).
    - `nominal(state [d])` -> actions [h, a]: the noise-free closed-loop BC sequence.

    Score = Σ_{t<h} γ^t source_reward(x_t, 0, x_{t+1}) over the decoded source states x, as in
    `cdpc.mpc.cross_domain_score` (zero source actions: there is no action correspondence).
    """

    def __init__(self, bc: BCPolicy, dynamics: EnsembleDynamics, decoder: Decoder,
                 source_reward: SourceReward, source_action_dim: int, horizon: int, gamma: float = 1.0,
                 action_low: Bound = -1.0, action_high: Bound = 1.0):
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
        self._bc_layers, self._bc_scale, self._bc_offset = _bc_weights(self.bc, device)
        self._dyn_state_in, self._dyn_action_in, self._dyn_layers = _dynamics_weights(self.dynamics, device)
        # the LSTM decoder's fast path; other decoders are called as modules (see _decode)
        self._lstm, self._head = (_decoder_weights(self.decoder, device) if isinstance(self.decoder, StateDecoder)
                                  else (None, None))
        self._discounts = self.gamma ** torch.arange(self.horizon, device=device, dtype=torch.float32)

    @torch.no_grad()
    def closed_loop(self, state: torch.Tensor, noise: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(actions [m, h, a], target states [m, h+1, d], scores [m]) of m noisy BC rollouts."""
        state = self._check_state(state)
        m = self._check_sequences("noise", noise)
        noise = self._to_layout(noise.to(self.device, torch.float32))
        actions, states = self._rollout(state, noise, closed_loop=True)
        scores = self._score_layout(states)
        return self._from_layout(actions, m), self._from_layout(states, m), self._scores_from_layout(scores, m)

    @torch.no_grad()
    def score(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Cross-domain return [m] of the given action sequences [m, h, a] (open loop)."""
        state = self._check_state(state)
        m = self._check_sequences("actions", actions)
        _, states = self._rollout(state, self._to_layout(actions.to(self.device, torch.float32)),
                                  closed_loop=False)
        return self._scores_from_layout(self._score_layout(states), m)

    @torch.no_grad()
    def nominal(self, state: torch.Tensor) -> torch.Tensor:
        """The noise-free closed-loop BC sequence [h, a] from `state` (clamped to the bounds)."""
        state = self._check_state(state)
        zero_noise = torch.zeros(self.horizon, 1, 1, self.action_dim, device=self.device)
        actions, _ = self._rollout(state, zero_noise, closed_loop=True, members=1)
        return actions[:, 0, 0]

    # ------------------------------------------------------------------ checks (once per call)

    def _check_state(self, state: torch.Tensor) -> torch.Tensor:
        if not isinstance(state, torch.Tensor) or state.shape != (self.state_dim,):
            shape = tuple(state.shape) if isinstance(state, torch.Tensor) else type(state).__name__
            raise ValueError(f"state must be a tensor of shape [{self.state_dim}], got {shape}")
        return state.to(self.device, torch.float32)

    def _check_sequences(self, name: str, x: torch.Tensor) -> int:
        if not isinstance(x, torch.Tensor) or x.ndim != 3 or x.shape[0] < 1 \
                or x.shape[1:] != (self.horizon, self.action_dim):
            shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"{name} must be a tensor of shape [m >= 1, {self.horizon}, {self.action_dim}], "
                             f"got {shape}")
        return x.shape[0]

    # ------------------------------------------------------------------ the ensemble layout

    def _to_layout(self, sequences: torch.Tensor) -> torch.Tensor:
        """[m, h, a] -> [h, M, rows, a] with candidate i = row·M + member, padded with zeros."""
        m, members = sequences.shape[0], self.members
        rows = -(-m // members)
        if rows * members != m:
            sequences = torch.cat([sequences, sequences.new_zeros(rows * members - m, *sequences.shape[1:])])
        return sequences.view(rows, members, self.horizon, -1).permute(2, 1, 0, 3).contiguous()

    def _from_layout(self, x: torch.Tensor, m: int) -> torch.Tensor:
        """[T, M, rows, ·] -> [m, T, ·] in candidate order (drops the padding)."""
        steps = x.shape[0]
        return x.permute(2, 1, 0, 3).reshape(-1, steps, x.shape[-1])[:m]

    def _scores_from_layout(self, scores: torch.Tensor, m: int) -> torch.Tensor:
        """[M, rows] -> [m]."""
        return scores.t().reshape(-1)[:m]

    # ------------------------------------------------------------------ the computation

    def _rollout(self, state: torch.Tensor, inputs: torch.Tensor, closed_loop: bool,
                 members: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Roll [h, M', rows, a] inputs (noise if closed_loop, else actions) from `state`.

        Returns (actions [h, M', rows, a], states [h+1, M', rows, d]). members = 1 runs the
        first member only (the nominal plan of one candidate, which is member 0's).
        """
        members = self.members if members is None else members
        (state_weight, first_bias), action_weight = self._dyn_state_in, self._dyn_action_in
        state_weight, first_bias, action_weight = state_weight[:members], first_bias[:members], action_weight[:members]
        later = [(weight[:members], bias[:members]) for weight, bias in self._dyn_layers]
        last = len(later) - 1

        states = torch.empty(self.horizon + 1, members, inputs.shape[2], self.state_dim, device=self.device)
        states[0] = state
        actions = torch.empty_like(inputs) if closed_loop else inputs
        for t in range(self.horizon):
            current = states[t]
            if closed_loop:
                torch.clamp(self._bc(current).add_(inputs[t]), self.action_low, self.action_high, out=actions[t])
            # first layer on [s, a] without concatenating them: s @ W_s + a @ W_a + b
            hidden = torch.baddbmm(first_bias, current, state_weight).baddbmm_(actions[t], action_weight).relu_()
            for index, (weight, bias) in enumerate(later):
                hidden = torch.baddbmm(bias, hidden, weight)
                if index < last:
                    hidden.relu_()
            torch.add(current, hidden, out=states[t + 1])  # the last layer already gives s' − s
        return actions, states

    def _bc(self, states: torch.Tensor) -> torch.Tensor:
        x = states
        last = len(self._bc_layers) - 1
        for index, (weight, bias) in enumerate(self._bc_layers):
            x = F.linear(x, weight, bias)
            x = F.gelu(x) if index < last else x.tanh_()
        return torch.addcmul(self._bc_offset, x, self._bc_scale)

    def _score_layout(self, states: torch.Tensor) -> torch.Tensor:
        """Scores [M, rows] of trajectories [h+1, M, rows, d]: decode, reward, discount, sum."""
        steps, members, rows, _ = states.shape
        trajectories = states.view(steps, members * rows, -1)  # time-major: what the LSTM reads
        source = self._decode(trajectories)  # [h+1, B, d_src]
        batch = source.shape[1]
        zero_actions = source.new_zeros(batch, self.horizon, self.source_action_dim)
        source = source.transpose(0, 1)  # [B, h+1, d_src], the reward's layout
        rewards = self.source_reward(source[:, :-1], zero_actions, source[:, 1:])
        if rewards.shape != (batch, self.horizon):
            raise ValueError(f"source_reward must return [{batch}, {self.horizon}], got {tuple(rewards.shape)}")
        return (rewards @ self._discounts).view(members, rows)

    def _decode(self, trajectories: torch.Tensor) -> torch.Tensor:
        """Target trajectories [T, B, d] (time-major) -> source states [T, B, d_src]."""
        if self._lstm is None:
            return self.decoder(trajectories.transpose(0, 1)).transpose(0, 1)
        batch, hidden = trajectories.shape[1], self.decoder.hidden
        zeros = trajectories.new_zeros(1, batch, hidden)
        features, _, _ = torch._VF.lstm(trajectories, (zeros, zeros), self._lstm, True, 1, 0.0, False, False, False)
        (w1, b1), (w2, b2) = self._head
        return F.linear(F.linear(features, w1, b1).relu_(), w2, b2)


# ------------------------------------------------------------------ reading out the weights


def _bc_weights(bc: BCPolicy, device: torch.device):
    """[(weight, bias)] of the BC MLP with the state normaliser folded into the first layer,
    and (scale, offset) of its tanh -> [low, high] rescaling."""
    linears = [module for module in bc.net if isinstance(module, torch.nn.Linear)]
    activations = [type(module) for module in bc.net if not isinstance(module, torch.nn.Linear)]
    if activations != [torch.nn.GELU] * (len(linears) - 1) + [torch.nn.Tanh] or \
            any(m.approximate != "none" for m in bc.net if isinstance(m, torch.nn.GELU)):
        raise ValueError("Imagination expects BCPolicy's Linear/GELU(exact) ... Linear/Tanh network")
    layers = [(_flush_subnormal(m.weight.detach().to(device, torch.float32)),
               _flush_subnormal(m.bias.detach().to(device, torch.float32))) for m in linears]
    mean, std = _stats(bc.state_normalizer, device)
    layers[0] = _fold_input(*layers[0], mean, std)
    low, high = bc.low.detach().to(device, torch.float32), bc.high.detach().to(device, torch.float32)
    scale = 0.5 * (high - low)
    return layers, scale, low + scale


def _flush_subnormal(weights: torch.Tensor) -> torch.Tensor:
    """A copy with subnormal floats (|w| < 1.2e-38) set to 0.

    Why: weight decay drives the weights of dead ReLU units towards 0, and a trained
    dynamics model holds thousands of subnormal weights. x86 CPUs multiply those ~10x
    slower: measured here, a control step took 59 ms instead of 8 ms. Zeroing them changes
    no prediction by more than ~1e-38 per weight.
    """
    tiny = torch.finfo(weights.dtype).tiny
    return torch.where(weights.abs() < tiny, torch.zeros_like(weights), weights)


def _dynamics_weights(dynamics: EnsembleDynamics, device: torch.device):
    """((state weight [M, d, H], bias [M, 1, H]), action weight [M, a, H], [(weight, bias)] of
    the later layers): normalisers folded into the first and last layers."""
    linears = [module for module in dynamics.net if isinstance(module, EnsembleLinear)]
    others = [type(module) for module in dynamics.net if not isinstance(module, EnsembleLinear)]
    if others != [torch.nn.ReLU] * (len(linears) - 1):
        raise ValueError("Imagination expects EnsembleDynamics' EnsembleLinear/ReLU network")
    layers = [(_flush_subnormal(m.weight.detach().to(device, torch.float32)),
               _flush_subnormal(m.bias.detach().to(device, torch.float32))) for m in linears]
    weight, bias = layers[0]
    d = dynamics.state_dim
    state_mean, state_std = _stats(dynamics.state_normalizer, device)
    action_mean, action_std = _stats(dynamics.action_normalizer, device)
    # x_norm @ W = x @ (W / std) - (mean / std) @ W, for the state and the action rows of W.
    state_weight = weight[:, :d] / state_std[:, None]
    action_weight = weight[:, d:] / action_std[:, None]
    bias = bias - (state_mean @ state_weight + action_mean @ action_weight)[:, None]
    # s' = s + delta_norm * std + mean: scale the last layer's columns, shift its bias.
    delta_mean, delta_std = _stats(dynamics.delta_normalizer, device)
    last_weight, last_bias = layers[-1]
    layers[-1] = (last_weight * delta_std, last_bias * delta_std + delta_mean)
    return (state_weight.contiguous(), bias.contiguous()), action_weight.contiguous(), layers[1:]


def _decoder_weights(decoder: StateDecoder, device: torch.device):
    """[w_ih, w_hh, b_ih, b_hh] of the LSTM with the target normaliser folded into w_ih/b_ih,
    and [(weight, bias)] of the head with the source de-normaliser folded into its last layer."""
    lstm = decoder.lstm
    if lstm.num_layers != 1 or lstm.bidirectional or not lstm.bias or lstm.proj_size:
        raise ValueError("Imagination expects StateDecoder's 1-layer unidirectional LSTM with biases")
    w_ih, w_hh, b_ih, b_hh = (p.detach().to(device, torch.float32).clone() for p in
                              (lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0))
    mean, std = _stats(decoder.target_normalizer, device)
    w_ih, b_ih = _fold_input(w_ih, b_ih, mean, std)
    linears = [module for module in decoder.head if isinstance(module, torch.nn.Linear)]
    if [type(module) for module in decoder.head] != [torch.nn.Linear, torch.nn.ReLU, torch.nn.Linear]:
        raise ValueError("Imagination expects StateDecoder's Linear/ReLU/Linear head")
    (w1, b1), (w2, b2) = [(m.weight.detach().to(device, torch.float32).clone(),
                           m.bias.detach().to(device, torch.float32).clone()) for m in linears]
    source_mean, source_std = _stats(decoder.source_normalizer, device)
    head = [(w1, b1), (w2 * source_std[:, None], b2 * source_std + source_mean)]
    return [w_ih.contiguous(), w_hh.contiguous(), b_ih, b_hh], head


def _stats(normalizer, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    return normalizer.mean.detach().to(device, torch.float32), normalizer.std.detach().to(device, torch.float32)


def _fold_input(weight: torch.Tensor, bias: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A layer y = W ((x − mean)/std) + b as y = W' x + b' (W [out, in], nn.Linear's layout)."""
    folded = weight / std
    return folded.contiguous(), bias - folded @ mean
