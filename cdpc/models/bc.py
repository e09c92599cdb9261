"""A behaviour-cloned target policy: the proposal distribution of the cross-domain planner.

MLP 64-128-64-32 with GELU and a tanh output scaled to the action bounds (the authors'
architecture), fitted by MSE to (state, action) pairs. Which pairs is the caller's choice —
e.g. the trajectories ranked best by a preference-fitted ranking (`cdpc.data.top_fraction`):
nothing here ranks or sees rewards.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from cdpc.models.fit import minimise
from cdpc.models.normalizer import Checkpointed, Normalizer, as_tensor, check_last_dim, inference_copy


class BCPolicy(Checkpointed):
    """states [..., d] → actions [..., a] inside [low, high]."""

    def __init__(self, state_dim: int, action_dim: int, low=None, high=None,
                 state_normalizer: Normalizer | None = None):
        super().__init__()
        self.state_dim, self.action_dim = int(state_dim), int(action_dim)
        low = np.broadcast_to(np.asarray(-1.0 if low is None else low, dtype=np.float64), (action_dim,)).copy()
        high = np.broadcast_to(np.asarray(1.0 if high is None else high, dtype=np.float64), (action_dim,)).copy()
        if not (np.isfinite(low).all() and np.isfinite(high).all() and (low < high).all()):
            raise ValueError(f"low and high must be finite with low < high, got {low} and {high}")
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))
        self.state_normalizer = state_normalizer or Normalizer(state_dim)
        if self.state_normalizer.dim != state_dim:
            raise ValueError(f"state_normalizer must have dim {state_dim}, got {self.state_normalizer.dim}")
        widths = [state_dim, 64, 128, 64, 32]
        layers: list[nn.Module] = []
        for width_in, width_out in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(width_in, width_out), nn.GELU()]
        self.net = nn.Sequential(*layers, nn.Linear(widths[-1], action_dim), nn.Tanh())

    def config(self) -> dict:
        # low/high are buffers, restored with the weights; placeholders suffice to rebuild.
        return {"state_dim": self.state_dim, "action_dim": self.action_dim}

    def forward(self, states) -> torch.Tensor:
        states = as_tensor(states, self.device)
        check_last_dim("states", states, self.state_dim)
        unit = self.net(self.state_normalizer.normalize(states))  # in (−1, 1)
        return self.low + (unit + 1.0) * 0.5 * (self.high - self.low)

    @torch.no_grad()
    def act(self, states):
        """Actions without gradients; a numpy array in gives a numpy array out."""
        actions = self(states)
        return actions.cpu().numpy() if not isinstance(states, torch.Tensor) else actions

    @torch.no_grad()
    def inference(self, device: torch.device) -> "BCInference":
        """This policy's inference form on `device` (cdpc.models.normalizer explains the idea)."""
        linears = [module for module in self.net if isinstance(module, nn.Linear)]
        layers = [(inference_copy(m.weight, device), inference_copy(m.bias, device)) for m in linears]
        layers[0] = self.state_normalizer.fold_into(*layers[0])
        low, high = self.low.detach().to(device, torch.float32), self.high.detach().to(device, torch.float32)
        scale = 0.5 * (high - low)
        return BCInference(layers, scale, low + scale)


class BCInference:
    """BCPolicy as plain tensors: actions = offset + scale · tanh(MLP(states)), states [..., d] on its device."""

    def __init__(self, layers: list[tuple[torch.Tensor, torch.Tensor]], scale: torch.Tensor, offset: torch.Tensor):
        self.layers, self.scale, self.offset = layers, scale, offset

    def __call__(self, states: torch.Tensor) -> torch.Tensor:
        x = states
        last = len(self.layers) - 1
        for index, (weight, bias) in enumerate(self.layers):
            x = F.linear(x, weight, bias)
            x = F.gelu(x) if index < last else x.tanh_()
        return torch.addcmul(self.offset, x, self.scale)


def train_bc(policy: BCPolicy, states, actions, *, iterations: int, batch_size: int = 128, lr: float = 5e-3,
             weight_decay: float = 1e-4, seed: int, progress: bool = True, weights=None) -> np.ndarray:
    """Regress policy(states) on actions by MSE; returns the loss of each iteration.

    weights [N] (optional, ≥ 0): minibatches are drawn with probability proportional to
    them instead of uniformly, so a pair of weight 0 is never used.
    """
    if iterations < 1 or batch_size < 1:
        raise ValueError(f"iterations and batch_size must be positive, got {iterations} and {batch_size}")
    device = policy.device
    states, actions = as_tensor(states, device), as_tensor(actions, device)
    check_last_dim("states", states, policy.state_dim, ndims=(2,))
    check_last_dim("actions", actions, policy.action_dim, ndims=(2,))
    n = states.shape[0]
    if n == 0 or actions.shape[0] != n:
        raise ValueError(f"states and actions must have the same number N > 0 of rows, "
                         f"got {states.shape[0]} and {actions.shape[0]}")
    if not (torch.isfinite(states).all() and torch.isfinite(actions).all()):
        raise ValueError("states or actions contain NaN or inf")
    generator = torch.Generator().manual_seed(seed)  # CPU indices: the same stream on every device
    if weights is not None:
        weights = torch.as_tensor(np.asarray(weights), dtype=torch.float64)
        if weights.shape != (n,) or not torch.isfinite(weights).all() or (weights < 0).any() or weights.sum() <= 0:
            raise ValueError(f"weights must be [{n}] finite, ≥ 0 and not all 0, got shape {tuple(weights.shape)}")

    def batch_loss(_step: int) -> torch.Tensor:
        if weights is None:
            rows = torch.randint(n, (batch_size,), generator=generator)
        else:
            rows = torch.multinomial(weights, batch_size, replacement=True, generator=generator)
        rows = rows.to(device)
        return ((policy(states[rows]) - actions[rows]) ** 2).mean()

    optimizer = torch.optim.Adam(policy.parameters(), lr=lr, weight_decay=weight_decay)
    return minimise(policy, optimizer, iterations, batch_loss, desc="bc", progress=progress)
