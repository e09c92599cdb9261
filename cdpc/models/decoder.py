"""The target→source state decoder φθ⁻¹ and the source→target encoder φω (DESIGN.md §1–2).

The decoder reads a whole target trajectory with an LSTM, so the source state it outputs at
step t may depend on the target states up to t (velocities, for instance, are easier to
infer from a history). Architecture as in the authors' code: 1-layer LSTM (hidden 128),
dropout 0.1, then Linear 128→64 → ReLU → Linear 64→d_src. The encoder, used only by L_rec,
is an MLP d_src→32→64→128→256→d_tar with ReLU.

Both work in normalised coordinates inside and in physical units outside: the decoder's
output is a source state the source reward and simulator understand directly.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from cdpc.models.normalizer import Checkpointed, Normalizer, as_tensor, check_last_dim, inference_copy


class StateDecoder(Checkpointed):
    """φθ⁻¹: target trajectory [B, T, d_tar] → decoded source states [B, T, d_src]."""

    def __init__(self, target_dim: int, source_dim: int, hidden: int = 128, dropout: float = 0.1,
                 target_normalizer: Normalizer | None = None, source_normalizer: Normalizer | None = None):
        super().__init__()
        self.target_dim, self.source_dim = int(target_dim), int(source_dim)
        self.hidden, self.dropout_p = int(hidden), float(dropout)
        self.target_normalizer = target_normalizer or Normalizer(target_dim)
        self.source_normalizer = source_normalizer or Normalizer(source_dim)
        _check_normalizer("target_normalizer", self.target_normalizer, target_dim)
        _check_normalizer("source_normalizer", self.source_normalizer, source_dim)

        self.lstm = nn.LSTM(target_dim, hidden, num_layers=1, batch_first=True)
        # nn.LSTM's own `dropout` only acts between stacked layers, i.e. never for one layer;
        # the authors' 0.1 is applied here, on the LSTM output, instead.
        self.dropout = nn.Dropout(dropout)
        self.head = nn.Sequential(nn.Linear(hidden, 64), nn.ReLU(), nn.Linear(64, source_dim))

    def config(self) -> dict:
        return {"target_dim": self.target_dim, "source_dim": self.source_dim,
                "hidden": self.hidden, "dropout": self.dropout_p}

    def forward(self, target_states: torch.Tensor) -> torch.Tensor:
        target_states = as_tensor(target_states, self.device)
        check_last_dim("target_states", target_states, self.target_dim, ndims=(3,))
        features, _ = self.lstm(self.target_normalizer.normalize(target_states))
        return self.source_normalizer.denormalize(self.head(self.dropout(features)))

    @torch.no_grad()
    def inference(self, device: torch.device) -> "DecoderInference":
        """This decoder's inference form on `device`, time-major: the target normaliser folded
        into the LSTM's input weights, the source de-normaliser into the head's last layer."""
        lstm = self.lstm
        w_ih, w_hh, b_ih, b_hh = (inference_copy(p, device, flush_subnormal=False) for p in
                                  (lstm.weight_ih_l0, lstm.weight_hh_l0, lstm.bias_ih_l0, lstm.bias_hh_l0))
        w_ih, b_ih = self.target_normalizer.fold_into(w_ih, b_ih)
        (w1, b1), (w2, b2) = [(inference_copy(m.weight, device, flush_subnormal=False),
                               inference_copy(m.bias, device, flush_subnormal=False))
                              for m in self.head if isinstance(m, nn.Linear)]
        source_mean, source_std = self.source_normalizer.stats(device)
        head = [(w1, b1), (w2 * source_std[:, None], b2 * source_std + source_mean)]
        return DecoderInference([w_ih.contiguous(), w_hh.contiguous(), b_ih, b_hh], head, self.hidden)


class DecoderInference:
    """StateDecoder as plain tensors on time-major trajectories: [T, B, d_tar] → [T, B, d_src].

    Time-major because that is the layout the planner's rollout produces and the LSTM kernel
    reads (`torch._VF.lstm`, the kernel behind nn.LSTM); eval semantics (no dropout).
    """

    def __init__(self, lstm: list[torch.Tensor], head: list[tuple[torch.Tensor, torch.Tensor]], hidden: int):
        self.lstm, self.head, self.hidden = lstm, head, hidden

    def __call__(self, trajectories: torch.Tensor) -> torch.Tensor:
        zeros = trajectories.new_zeros(1, trajectories.shape[1], self.hidden)
        features, _, _ = torch._VF.lstm(trajectories, (zeros, zeros), self.lstm, True, 1, 0.0, False, False, False)
        (w1, b1), (w2, b2) = self.head
        return F.linear(F.linear(features, w1, b1).relu_(), w2, b2)


class StateEncoder(Checkpointed):
    """φω: source states [..., d_src] → target states [..., d_tar], for the L_rec cycle."""

    def __init__(self, source_dim: int, target_dim: int,
                 source_normalizer: Normalizer | None = None, target_normalizer: Normalizer | None = None):
        super().__init__()
        self.source_dim, self.target_dim = int(source_dim), int(target_dim)
        self.source_normalizer = source_normalizer or Normalizer(source_dim)
        self.target_normalizer = target_normalizer or Normalizer(target_dim)
        _check_normalizer("source_normalizer", self.source_normalizer, source_dim)
        _check_normalizer("target_normalizer", self.target_normalizer, target_dim)
        widths = [source_dim, 32, 64, 128, 256]
        layers: list[nn.Module] = []
        for width_in, width_out in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(width_in, width_out), nn.ReLU()]
        self.net = nn.Sequential(*layers, nn.Linear(widths[-1], target_dim))

    def config(self) -> dict:
        return {"source_dim": self.source_dim, "target_dim": self.target_dim}

    def forward(self, source_states: torch.Tensor) -> torch.Tensor:
        source_states = as_tensor(source_states, self.device)
        check_last_dim("source_states", source_states, self.source_dim)
        return self.target_normalizer.denormalize(self.net(self.source_normalizer.normalize(source_states)))


def _check_normalizer(name: str, normalizer: Normalizer, dim: int) -> None:
    if not isinstance(normalizer, Normalizer) or normalizer.dim != dim:
        raise ValueError(f"{name} must be a Normalizer of dim {dim}, got {normalizer!r}")
