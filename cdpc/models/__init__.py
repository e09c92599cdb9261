"""Learned models of the study: the state decoder/encoder, the target dynamics, the BC policy.

Modules:
  normalizer  per-dimension statistics stored in each model; the shared checkpoint format
  decoder     StateDecoder φθ⁻¹ (LSTM, target→source) and StateEncoder φω (MLP, source→target)
  dynamics    EnsembleDynamics (members batched in one matmul a layer) and its training loop
  bc          BCPolicy (tanh-bounded MLP) and its training loop
  fit         the minibatch loop of one loss (BC, the reward model of SAC-Off-RM)
  state_map   MLPMap: a per-step map between domains (the baselines' state and action maps)

Every model here learns behind the reward firewall: it receives states and actions only.
"""

from cdpc.models.bc import BCPolicy, train_bc
from cdpc.models.decoder import StateDecoder, StateEncoder
from cdpc.models.dynamics import EnsembleDynamics, EnsembleLinear, dynamics_normalizers, train_dynamics
from cdpc.models.normalizer import Checkpointed, Normalizer
from cdpc.models.state_map import MLPMap

__all__ = [
    "BCPolicy", "train_bc",
    "StateDecoder", "StateEncoder",
    "EnsembleDynamics", "EnsembleLinear", "dynamics_normalizers", "train_dynamics",
    "Checkpointed", "Normalizer",
    "MLPMap",
]
