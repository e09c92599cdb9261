"""A per-step map between domains: an MLP from one space to another, with stored statistics.

The baselines learn correspondences step by step, without the LSTM's history: DCC's and
CMD's state map (target → source) and action maps, CAT's state and action encoders, the
naive method's action encoder. All of them are this one module:

    x [..., in_dim] → y [..., out_dim]

working in normalised coordinates inside and in physical units outside (the `in_normalizer`
and `out_normalizer` buffers, saved with the weights). With `low`/`high` the output is
squashed by tanh into those bounds (action maps: the env's action box); without, it is
unbounded (state maps).

A state map reads [B, T, d] like `StateDecoder` does, so the planner (`cdpc.mpc`) and the
preference accuracy (`cdpc.evaluate`) take either as "the decoder".
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from cdpc.models.normalizer import Checkpointed, Normalizer, as_tensor, check_last_dim

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}


class MLPMap(Checkpointed):
    """x [..., in_dim] → y [..., out_dim]; bounded to [low, high] by tanh when bounds are given."""

    def __init__(self, in_dim: int, out_dim: int, hidden: tuple[int, ...] | list[int] = (64, 256),
                 activation: str = "relu", low=None, high=None,
                 in_normalizer: Normalizer | None = None, out_normalizer: Normalizer | None = None):
        super().__init__()
        self.in_dim, self.out_dim = int(in_dim), int(out_dim)
        self.hidden = tuple(int(width) for width in hidden)
        if self.in_dim < 1 or self.out_dim < 1 or min(self.hidden, default=1) < 1:
            raise ValueError(f"dims and hidden widths must be positive, got {in_dim}, {out_dim}, {hidden}")
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {', '.join(ACTIVATIONS)}, got {activation!r}")
        self.activation = activation
        self.bounded = low is not None or high is not None
        if self.bounded:
            low = np.broadcast_to(np.asarray(-1.0 if low is None else low, dtype=np.float64), (out_dim,)).copy()
            high = np.broadcast_to(np.asarray(1.0 if high is None else high, dtype=np.float64), (out_dim,)).copy()
            if not (np.isfinite(low).all() and np.isfinite(high).all() and (low < high).all()):
                raise ValueError(f"low and high must be finite with low < high, got {low} and {high}")
        else:
            low, high = np.full(out_dim, -np.inf), np.full(out_dim, np.inf)
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))
        self.in_normalizer = in_normalizer or Normalizer(self.in_dim)
        # a bounded output is placed by the bounds, not by output statistics
        self.out_normalizer = Normalizer(self.out_dim) if self.bounded else (out_normalizer or Normalizer(self.out_dim))
        for name, normalizer, dim in (("in_normalizer", self.in_normalizer, self.in_dim),
                                      ("out_normalizer", self.out_normalizer, self.out_dim)):
            if not isinstance(normalizer, Normalizer) or normalizer.dim != dim:
                raise ValueError(f"{name} must be a Normalizer of dim {dim}, got {normalizer!r}")
        widths = [self.in_dim, *self.hidden]
        layers: list[nn.Module] = []
        for width_in, width_out in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(width_in, width_out), ACTIVATIONS[activation]()]
        self.net = nn.Sequential(*layers, nn.Linear(widths[-1], self.out_dim))

    # the names the planner and the preference accuracy read off "a decoder"
    @property
    def target_dim(self) -> int:
        return self.in_dim

    @property
    def source_dim(self) -> int:
        return self.out_dim

    def config(self) -> dict:
        # bounds and statistics are buffers; finite placeholders rebuild a bounded map
        return {"in_dim": self.in_dim, "out_dim": self.out_dim, "hidden": list(self.hidden),
                "activation": self.activation, **({"low": -1.0, "high": 1.0} if self.bounded else {})}

    def inference(self, device: torch.device):
        """The decoder interface of the planner (cdpc.imagination): time-major trajectories
        [T, B, in_dim] → [T, B, out_dim]; a per-step map runs as the module itself."""
        @torch.no_grad()
        def decode(trajectories: torch.Tensor) -> torch.Tensor:
            return self(trajectories.transpose(0, 1)).transpose(0, 1)

        return decode

    def forward(self, x) -> torch.Tensor:
        x = as_tensor(x, self.device)
        check_last_dim("x", x, self.in_dim)
        y = self.net(self.in_normalizer.normalize(x))
        if self.bounded:
            return self.low + (torch.tanh(y) + 1.0) * 0.5 * (self.high - self.low)
        return self.out_normalizer.denormalize(y)
