"""A learned target dynamics model: an ensemble of MLPs predicting normalised state deltas.

Why an ensemble: the cross-domain planner rolls the model out for h steps, and members that
disagree show where the data runs out. Why deltas: consecutive states are close, so
s' − s is small and well scaled after normalisation, far easier to fit than s' itself.

All members are evaluated at once: each layer holds weights [members, in, out] and runs one
batched matmul (`torch.baddbmm`) for every member, so there is no Python loop over members
(the same layout as mbrl-lib's ensemble layers). Trained on (s, a, s') of D_tar; no rewards.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from tqdm.auto import trange

from cdpc.models.normalizer import Checkpointed, Normalizer, as_tensor, check_last_dim, inference_copy


class EnsembleLinear(nn.Module):
    """`members` independent linear layers: x [M, B, in] → x @ W[m] + b[m], [M, B, out]."""

    def __init__(self, members: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(members, 1, out_features))
        # The same default as nn.Linear, drawn independently for each member.
        bound = 1.0 / math.sqrt(in_features)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """x [M', B, in] for the members selected by `members` (all by default)."""
        return torch.baddbmm(self.bias[members], x, self.weight[members])

    def extra_repr(self) -> str:
        members, in_features, out_features = self.weight.shape
        return f"members={members}, in_features={in_features}, out_features={out_features}"


def dynamics_normalizers(transitions) -> dict[str, Normalizer]:
    """Statistics of states, actions and deltas s' − s; pass as `EnsembleDynamics(..., **these)`."""
    states, actions, next_states = _transition_arrays(transitions)
    return {"state_normalizer": Normalizer.from_data(states),
            "action_normalizer": Normalizer.from_data(actions),
            "delta_normalizer": Normalizer.from_data(next_states - states)}


class EnsembleDynamics(Checkpointed):
    """s' = s + denormalize(f_m(normalize(s), normalize(a))) for each member m.

    `layers` hidden layers of width `hidden` with ReLU (the authors' model: 5 × 250).
    """

    def __init__(self, state_dim: int, action_dim: int, members: int = 5, hidden: int = 250, layers: int = 5,
                 state_normalizer: Normalizer | None = None, action_normalizer: Normalizer | None = None,
                 delta_normalizer: Normalizer | None = None):
        super().__init__()
        if members < 1 or hidden < 1 or layers < 1:
            raise ValueError(f"members, hidden and layers must be positive, got {members}, {hidden}, {layers}")
        self.state_dim, self.action_dim = int(state_dim), int(action_dim)
        self.members, self.hidden, self.layers = int(members), int(hidden), int(layers)
        self.state_normalizer = state_normalizer or Normalizer(state_dim)
        self.action_normalizer = action_normalizer or Normalizer(action_dim)
        self.delta_normalizer = delta_normalizer or Normalizer(state_dim)
        for name, dim in (("state_normalizer", state_dim), ("action_normalizer", action_dim),
                          ("delta_normalizer", state_dim)):
            if getattr(self, name).dim != dim:
                raise ValueError(f"{name} must have dim {dim}, got {getattr(self, name).dim}")

        widths = [state_dim + action_dim] + [hidden] * layers
        blocks: list[nn.Module] = []
        for width_in, width_out in zip(widths[:-1], widths[1:]):
            blocks += [EnsembleLinear(members, width_in, width_out), nn.ReLU()]
        self.net = nn.Sequential(*blocks, EnsembleLinear(members, hidden, state_dim))

    def config(self) -> dict:
        return {"state_dim": self.state_dim, "action_dim": self.action_dim, "members": self.members,
                "hidden": self.hidden, "layers": self.layers}

    def _inputs(self, states, actions) -> tuple[torch.Tensor, torch.Tensor]:
        """Check shapes; give both a leading member dimension, [M, B, ·]."""
        states, actions = as_tensor(states, self.device), as_tensor(actions, self.device)
        check_last_dim("states", states, self.state_dim, ndims=(2, 3))
        check_last_dim("actions", actions, self.action_dim, ndims=(2, 3))
        if states.shape[:-1] != actions.shape[:-1]:
            raise ValueError(f"states {tuple(states.shape)} and actions {tuple(actions.shape)} "
                             "must share their leading dimensions")
        if states.ndim == 2:  # the same batch for every member
            states = states.expand(self.members, *states.shape)
            actions = actions.expand(self.members, *actions.shape)
        elif states.shape[0] != self.members:
            raise ValueError(f"states of shape [M, B, d] must have M = members = {self.members}, "
                             f"got {tuple(states.shape)}")
        return states, actions

    def predict_normalized_delta(self, states, actions) -> torch.Tensor:
        """The raw network output [M, B, d]: what training regresses on normalised deltas."""
        states, actions = self._inputs(states, actions)
        return self._run(self._network_input(states, actions))

    def _network_input(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.state_normalizer.normalize(states), self.action_normalizer.normalize(actions)], dim=-1)

    def _run(self, x: torch.Tensor, members: slice = slice(None)) -> torch.Tensor:
        """The MLPs of the selected members on x [M', B, in]; a subset costs only its share."""
        for module in self.net:
            x = module(x, members) if isinstance(module, EnsembleLinear) else module(x)
        return x

    def forward(self, states, actions) -> torch.Tensor:
        """Each member's next states [M, B, d] from states/actions [M, B, ·] or [B, ·] (shared)."""
        states, actions = self._inputs(states, actions)
        return states + self.delta_normalizer.denormalize(self.predict_normalized_delta(states, actions))

    @torch.no_grad()
    def predict(self, states, actions, member: str | int = "mean",
                generator: torch.Generator | None = None) -> torch.Tensor:
        """Next states [..., d] for any leading shape, for planning (no gradients).

        member: "mean" averages the members' predictions; "random" takes, for each sample,
        the prediction of a member drawn uniformly (with `generator`, on the model's device);
        an int picks that member and computes only it (1/members of the cost); "spread"
        propagates sample i by member i mod members, so a batch of candidates sees every
        member for the cost of one (the planner should keep each candidate's index fixed
        over its rollout, so that each trajectory is one member's).
        """
        states, actions = as_tensor(states, self.device), as_tensor(actions, self.device)
        check_last_dim("states", states, self.state_dim)
        check_last_dim("actions", actions, self.action_dim)
        if states.shape[:-1] != actions.shape[:-1]:
            raise ValueError(f"states {tuple(states.shape)} and actions {tuple(actions.shape)} "
                             "must share their leading dimensions")
        leading = states.shape[:-1]
        flat_states, flat_actions = states.reshape(-1, self.state_dim), actions.reshape(-1, self.action_dim)
        if isinstance(member, (int, np.integer)) and not isinstance(member, bool):
            if not 0 <= member < self.members:
                raise ValueError(f"member must be in [0, {self.members}), got {member}")
            x = self._network_input(flat_states, flat_actions)[None]  # [1, N, in]: this member only
            delta = self._run(x, slice(member, member + 1))[0]
            chosen = flat_states + self.delta_normalizer.denormalize(delta)
        elif member == "spread":
            chosen = self._spread(flat_states, flat_actions)
        elif member == "mean":
            chosen = self(flat_states, flat_actions).mean(dim=0)
        elif member == "random":
            every = self(flat_states, flat_actions)
            picks = torch.randint(self.members, (flat_states.shape[0],), generator=generator, device=self.device)
            chosen = every[picks, torch.arange(flat_states.shape[0], device=self.device)]
        else:
            raise ValueError(f"member must be 'mean', 'random', 'spread' or an int, got {member!r}")
        return chosen.reshape(*leading, self.state_dim)

    def _spread(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Sample i through member i mod M: pad N up to a multiple of M, lay rows out [M, N/M, ·]."""
        n, members = states.shape[0], self.members
        padded = -(-n // members) * members
        x = self._network_input(states, actions)
        x = torch.cat([x, x.new_zeros(padded - n, x.shape[1])])
        # row r = k·M + m goes to member m: view [N/M, M, in], then members first
        x = x.view(padded // members, members, -1).transpose(0, 1)
        delta = self._run(x).transpose(0, 1).reshape(padded, self.state_dim)[:n]
        return states + self.delta_normalizer.denormalize(delta)


    @torch.no_grad()
    def inference(self, device: torch.device) -> "DynamicsInference":
        """This ensemble's inference form on `device`: normalisers folded into the first layer
        (inputs) and the last (the delta's de-normaliser); cdpc.models.normalizer explains it."""
        linears = [module for module in self.net if isinstance(module, EnsembleLinear)]
        layers = [(inference_copy(m.weight, device), inference_copy(m.bias, device)) for m in linears]
        weight, bias = layers[0]
        d = self.state_dim
        state_mean, state_std = self.state_normalizer.stats(device)
        action_mean, action_std = self.action_normalizer.stats(device)
        # x_norm @ W = x @ (W / std) - (mean / std) @ W, for the state and the action rows of W.
        state_weight = weight[:, :d] / state_std[:, None]
        action_weight = weight[:, d:] / action_std[:, None]
        bias = bias - (state_mean @ state_weight + action_mean @ action_weight)[:, None]
        # s' = s + delta_norm * std + mean: scale the last layer's columns, shift its bias.
        delta_mean, delta_std = self.delta_normalizer.stats(device)
        last_weight, last_bias = layers[-1]
        layers[-1] = (last_weight * delta_std, last_bias * delta_std + delta_mean)
        return DynamicsInference(state_weight.contiguous(), bias.contiguous(), action_weight.contiguous(), layers[1:])


class DynamicsInference:
    """EnsembleDynamics as plain tensors, in the ensemble's layout [members, rows, ·].

    `step(states, actions)` gives each member's next states for its own rows, the first layer
    applied to [s, a] without concatenating them (s @ W_s + a @ W_a + b); `first(k)` is the
    form of the first k members only (a one-member rollout costs a member's share).
    """

    def __init__(self, state_weight: torch.Tensor, first_bias: torch.Tensor, action_weight: torch.Tensor,
                 later: list[tuple[torch.Tensor, torch.Tensor]]):
        self.state_weight, self.first_bias, self.action_weight, self.later = state_weight, first_bias, action_weight, later
        self.members = state_weight.shape[0]

    def first(self, members: int) -> "DynamicsInference":
        return DynamicsInference(self.state_weight[:members], self.first_bias[:members],
                                 self.action_weight[:members], [(w[:members], b[:members]) for w, b in self.later])

    def step(self, states: torch.Tensor, actions: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """Next states [M, rows, d] of states [M, rows, d] and actions [M, rows, a] (into `out` if given)."""
        hidden = torch.baddbmm(self.first_bias, states, self.state_weight).baddbmm_(actions, self.action_weight).relu_()
        last = len(self.later) - 1
        for index, (weight, bias) in enumerate(self.later):
            hidden = torch.baddbmm(bias, hidden, weight)
            if index < last:
                hidden.relu_()
        return torch.add(states, hidden, out=out)  # the last layer already gives s' − s


def train_dynamics(model: EnsembleDynamics, transitions, *, iterations: int, batch_size: int = 128,
                   lr: float = 1e-3, weight_decay: float = 1e-4, seed: int, progress: bool = True) -> np.ndarray:
    """Fit every member to normalised deltas by MSE, each on its own bootstrap sample of the data.

    transitions: anything with `states`, `actions`, `next_states` [N, ·] (e.g.
    `TargetDataset.transitions`). Every row is a pair that exists in the data: the flat view
    pairs each action with the observation that followed it, terminal ones included, and
    never pairs the last state of one episode with the first of the next.
    The normalisers are not changed here (build the model with `dynamics_normalizers`).
    Returns the mean member loss at each iteration, [iterations].
    """
    if iterations < 1 or batch_size < 1:
        raise ValueError(f"iterations and batch_size must be positive, got {iterations} and {batch_size}")
    states, actions, next_states = _transition_arrays(transitions, model.state_dim, model.action_dim)
    device = model.device
    states, actions = as_tensor(states, device), as_tensor(actions, device)
    targets = model.delta_normalizer.normalize(as_tensor(next_states, device) - states)

    # Index streams drawn on the CPU from our own generator: the same on every device.
    generator = torch.Generator().manual_seed(seed)
    n = states.shape[0]
    bootstrap = torch.randint(n, (model.members, n), generator=generator)  # each member's resample

    optimizer = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    losses = np.empty(iterations)
    model.train()
    bar = trange(iterations, desc="dynamics", disable=not progress)
    for step in bar:
        positions = torch.randint(n, (model.members, batch_size), generator=generator)
        rows = torch.gather(bootstrap, 1, positions).to(device)  # [M, B]
        predicted = model.predict_normalized_delta(states[rows], actions[rows])
        per_member = ((predicted - targets[rows]) ** 2).mean(dim=(1, 2))
        optimizer.zero_grad()
        per_member.sum().backward()  # members share nothing: the sum trains each on its own loss
        optimizer.step()
        losses[step] = per_member.mean().item()
        if progress and step % 100 == 0:
            bar.set_postfix(loss=f"{losses[step]:.4f}")
    model.eval()
    return losses


def _transition_arrays(transitions, state_dim: int | None = None, action_dim: int | None = None):
    """(states, actions, next_states) as float32 arrays, checked for shape and finiteness."""
    try:
        states, actions, next_states = transitions.states, transitions.actions, transitions.next_states
    except AttributeError as error:
        raise ValueError("transitions must have states, actions and next_states "
                         f"(e.g. TargetDataset.transitions), got {type(transitions).__name__}") from error
    states, actions, next_states = (np.asarray(x, dtype=np.float32) for x in (states, actions, next_states))
    if states.ndim != 2 or states.shape[0] == 0:
        raise ValueError(f"transitions.states must have shape [N, d] with N > 0, got {states.shape}")
    if state_dim is not None and states.shape[1] != state_dim:
        raise ValueError(f"transitions.states must have shape [N, {state_dim}], got {states.shape}")
    if next_states.shape != states.shape:
        raise ValueError(f"transitions.next_states must have shape {states.shape}, got {next_states.shape}")
    if actions.ndim != 2 or actions.shape[0] != states.shape[0] or \
            (action_dim is not None and actions.shape[1] != action_dim):
        expected = f"[{states.shape[0]}, {action_dim if action_dim is not None else 'a'}]"
        raise ValueError(f"transitions.actions must have shape {expected}, got {actions.shape}")
    for name, array in (("states", states), ("actions", actions), ("next_states", next_states)):
        if not np.isfinite(array).all():
            raise ValueError(f"transitions.{name} contains NaN or inf")
    return states, actions, next_states
