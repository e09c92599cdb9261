"""DCC (Zhang et al. 2021, "Learning cross-domain correspondence for control with dynamics
cycle-consistency"): state and action correspondences from unpaired data, no reward.

What is built (DESIGN.md §2, the authors' `sjtuzq/Cycle_Dynamics`): a forward model F_src
trained first on source data and frozen (`correspondence.fit_source_model`); a state map
G: s_tar → s_src (MLP 64→256), action maps P: a_tar → a_src and H: a_src → a_tar; training in
`rounds`, each of two phases of `steps_per_round` steps:

1. state phase (G and its discriminator D; P, H frozen):
   D: LSGAN on source states vs G(s_tar);
   G: adversarial_weight · (D(G(s)) − 1)² + dynamics_weight · |F_src(G(s), P(a)) − G(s′)|;
2. action phase (P and H; G frozen):
   dynamics_weight · |F_src(G(s), P(a)) − G(s′)| + action_cycle_weight ·
   (|P(H(a_src)) − a_src| + |H(P(a_tar)) − a_tar|).

Params `dcc` holds the authors' settings (batch 32, lr 1e-4, weights 10 / 100 / 30, 3 rounds of 7,000 steps).
Adam with β1 = 0.5 (their GAN code's). One deviation, said here: the dynamics L1 is measured
per source coordinate in units of that coordinate's spread in the source data (see
`correspondence`), so that no coordinate's units dominate. No state reconstruction map
G′ (source → target) is trained: the brief's optional cycle is left out.

The learner sees the target data through `TargetDataset` only (reward firewall): no target
reward, no preference, no behaviour label is read.
"""

from __future__ import annotations

from pathlib import Path

import torch

from cdpc.baselines import correspondence as corr
from cdpc.baselines.correspondence import CorrespondenceResult, checkpoint_iterations, checkpoint_path  # noqa: F401
from cdpc.config import DCCParams
from cdpc.data import SourceDataset, TargetDataset

DCCResult = CorrespondenceResult
LOG_COLUMNS = ("phase", "discriminator", "adversarial", "dynamics", "action_cycle")
STATE_PHASE, ACTION_PHASE = 0, 1


def total_steps(settings: DCCParams) -> int:
    """DCC's steps in all: 2 phases · rounds · steps_per_round."""
    return 2 * settings.rounds * settings.steps_per_round


def train_dcc(target: TargetDataset, source: SourceDataset, source_model, settings: DCCParams, *, seed: int,
              out_dir: str | Path, progress: bool = True, initial_maps: corr.Maps | None = None) -> DCCResult:
    """Train G, P, H by DCC; checkpoints and the log in `out_dir`; resumes a killed run there.

    settings: params `dcc` (source_model_iterations is the caller's, for F_src).
    source_model: the frozen F_src (`fit_source_model`), or any module (s, a) → [M, B, d_src].
    """
    if not isinstance(settings, DCCParams):
        raise TypeError(f"settings must be the params section dcc (DCCParams), got {type(settings).__name__}")
    parts = corr.training_parts(target, source, source_model, settings, seed=seed, transitions=False,
                                initial_maps=initial_maps)
    maps, discriminator = parts.maps, parts.discriminator
    action_maps = [maps.source_action_map, maps.target_action_map]
    optimizers = {"state_map": corr.adam(maps.state_map.parameters(), settings.lr),
                  "action_maps": corr.adam([p for m in action_maps for p in m.parameters()], settings.lr),
                  "discriminator": corr.adam(discriminator.parameters(), settings.lr)}

    def state_phase(states, actions, next_states, source_states) -> dict:
        mapped, mapped_next = maps.state_map(states), maps.state_map(next_states)
        d_loss = corr.discriminator_update(discriminator, optimizers["discriminator"], source_states, mapped)
        with torch.no_grad():
            source_actions = maps.source_action_map(actions)
        adversarial = corr.adversarial_term(discriminator, mapped)
        dynamics = parts.dynamics_cycle(mapped, source_actions, mapped_next)
        corr.minimise(optimizers["state_map"],
                      settings.adversarial_weight * adversarial + settings.dynamics_weight * dynamics)
        return {"discriminator": d_loss, "adversarial": adversarial.item(), "dynamics": dynamics.item(),
                "action_cycle": float("nan")}

    def action_phase(states, actions, next_states, source_actions) -> dict:
        with torch.no_grad():
            mapped, mapped_next = maps.state_map(states), maps.state_map(next_states)
        dynamics = parts.dynamics_cycle(mapped, maps.source_action_map(actions), mapped_next)
        cycle = parts.action_cycle(source_actions, actions)
        corr.minimise(optimizers["action_maps"],
                      settings.dynamics_weight * dynamics + settings.action_cycle_weight * cycle)
        return {"discriminator": float("nan"), "adversarial": float("nan"), "dynamics": dynamics.item(),
                "action_cycle": cycle.item()}

    def step(global_step: int) -> dict:
        (states, actions, next_states), (source_states, source_actions, _) = parts.batches()
        phase = (global_step // settings.steps_per_round) % 2
        if phase == STATE_PHASE:
            row = state_phase(states, actions, next_states, source_states)
        else:
            row = action_phase(states, actions, next_states, source_actions)
        return {"phase": phase, **row}

    run_id = corr.run_id(settings, seed, target, source, "dcc", initial_maps)
    return corr.run_resumable(out_dir=out_dir, run_id=run_id, maps=maps,
                              modules={**maps.by_name(), "discriminator": discriminator}, optimizers=optimizers,
                              generator=parts.generator, step=step, total_steps=total_steps(settings),
                              checkpoint_every=settings.checkpoint_every, log_columns=LOG_COLUMNS, desc="dcc",
                              progress=progress)
