"""The losses of CDPC's decoder training (Eq. 2–5 of the paper).

    L_total = L_pref + β1·L_dcc + β2·L_rec                                  (Eq. 5)

* L_pref (Eq. 2): a decoder is preference consistent when the source returns of decoded
  trajectories (`cdpc.returns.decoded_source_return`) keep the order of the target
  preferences. Bradley–Terry cross-entropy on the return difference; for a strict label
  τ_i ≻ τ_j it is log(1 + exp(R_j − R_i)).
* L_dcc (Eq. 3): dynamics cycle consistency, ‖T_src(φ⁻¹(s), a) − φ⁻¹(s′)‖² with
  a ∼ π_src(φ⁻¹(s)). Two forms: the true simulator (its next state a constant: no gradient
  flows through MuJoCo) and a learned, differentiable source dynamics model.
* L_rec (Eq. 4): ‖φω(φ⁻¹(s)) − s‖², an encoder back to the target space, so the decoder
  keeps the information of the target state.

Each function takes tensors and callables, never datasets: the training loop decides what
is decoded, which actions π_src takes and which pairs are labelled. None sees a target
reward (reward firewall).
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F

Tensor = torch.Tensor


def preference_loss(returns_first: Tensor, returns_second: Tensor, labels: Tensor) -> Tensor:
    """Eq. 2, mean over pairs. labels: 1 = first preferred, 0 = second, 0.5 = equal.

    −[y·log σ(R1 − R2) + (1 − y)·log σ(R2 − R1)]; at y = 1 this is log(1 + exp(R2 − R1)).
    """
    if not (returns_first.shape == returns_second.shape == labels.shape):
        raise ValueError(f"returns_first, returns_second and labels must have one shape, got "
                         f"{tuple(returns_first.shape)}, {tuple(returns_second.shape)}, {tuple(labels.shape)}")
    margin = returns_first - returns_second
    labels = labels.to(margin.dtype)
    return (labels * F.softplus(-margin) + (1 - labels) * F.softplus(margin)).mean()


def dcc_loss_simulator(decoded: Tensor, decoded_next: Tensor, source_actions: Tensor, simulate: Callable) -> Tensor:
    """Eq. 3 with the true source simulator: mean ‖simulate(φ⁻¹(s), a) − φ⁻¹(s′)‖².

    decoded, decoded_next [B, d_src]; source_actions [B, a_src] (from π_src at `decoded`);
    simulate(states, actions) -> next states (cdpc.envs.simulate.simulate). The simulated
    next state is a constant: the simulator is not differentiable, so the gradient reaches
    the decoder through φ⁻¹(s′) only (as in the authors' code).
    Rows the simulator could not step (a non-finite next state: a badly decoded state early
    in training can make MuJoCo diverge) carry no information and are left out of the mean.
    """
    with torch.no_grad():
        simulated = torch.as_tensor(simulate(decoded.detach(), source_actions.detach()),
                                    dtype=decoded_next.dtype, device=decoded_next.device)
    finite = torch.isfinite(simulated).all(-1)
    if not finite.any():
        return decoded_next.sum() * 0.0
    return ((simulated[finite] - decoded_next[finite]) ** 2).sum(-1).mean()


def dcc_loss_model(decoded: Tensor, decoded_next: Tensor, source_actions: Tensor, source_dynamics: Callable) -> Tensor:
    """Eq. 3 with a learned, differentiable source model: mean ‖f(φ⁻¹(s), a) − φ⁻¹(s′)‖².

    The gradient reaches the decoder through both φ⁻¹(s) (via f) and φ⁻¹(s′).
    """
    predicted = source_dynamics(decoded, source_actions)
    if predicted.shape != decoded_next.shape:
        raise ValueError(f"source_dynamics returned shape {tuple(predicted.shape)}, expected {tuple(decoded_next.shape)}")
    return ((predicted - decoded_next) ** 2).sum(-1).mean()


def reconstruction_loss(reconstructed: Tensor, target_states: Tensor, scale: Tensor | None = None) -> Tensor:
    """Eq. 4: mean ‖φω(φ⁻¹(s)) − s‖², optionally per dimension divided by `scale` (e.g. the
    target states' std, so no dimension dominates by its units)."""
    if reconstructed.shape != target_states.shape:
        raise ValueError(f"reconstructed and target_states must have one shape, got "
                         f"{tuple(reconstructed.shape)} and {tuple(target_states.shape)}")
    error = reconstructed - target_states
    if scale is not None:
        error = error / scale
    return (error ** 2).sum(-1).mean()


def total_loss(pref: Tensor, dcc: Tensor, rec: Tensor, *, beta_dcc: float, beta_rec: float,
               use_preferences: bool) -> Tensor:
    """Eq. 5: L_pref + β1·L_dcc + β2·L_rec (params decoder.beta_dcc, beta_rec: the authors' 0.1, 0.3).

    use_preferences=False is the ablation of Fig. 7 (no L_pref): the same code, one switch.
    """
    loss = beta_dcc * dcc + beta_rec * rec
    return loss + pref if use_preferences else loss
