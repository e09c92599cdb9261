"""CMD (Gui et al. 2023, unsupervised cross-morphology domain policy adaptation), from its
description: there is no public code, so this is what was built and why.

The paper's description (DESIGN.md §1): adversarial alignment of mapped target states with
source states, plus dynamics cycle consistency, learned without rewards or paired data. Its
distinguishing points against DCC, as implemented here:

* **alignment of motion, not of poses.** The discriminator scores transitions: pairs
  (G(s), G(s′)) of a mapped target transition against source pairs (s, s′). A state map that
  places every target state on the source state manifold but scrambles which states follow
  which is rejected, which a per-state discriminator (DCC's) cannot do.
* **joint training.** G, P and H take one Adam step together on
  adversarial_weight · (D(G(s), G(s′)) − 1)² + dynamics_weight · |F_src(G(s), P(a)) − G(s′)|
  + action_cycle_weight · (|P(H(a_src)) − a_src| + |H(P(a_tar)) − a_tar|),
  after one LSGAN step of D; there are no alternating phases.
* **H is trained to invert P** (the action cycle), and acts: the policy in the target is
  a_tar = H(π_src(G(s_tar))) (`correspondence.MappedSourcePolicy`).

The forward model F_src is trained on source data and frozen (`fit_source_model`), as DCC's.
Params `cmd` follows DCC's settings where the paper gives none (batch 32, lr 1e-4, weights 10 / 100 / 30),
so that the two baselines differ by method, not by tuning; `steps` = DCC's total (42,000).

Reward firewall: the target data is read through `TargetDataset` only; no target reward,
preference or behaviour label is used.
"""

from __future__ import annotations

from pathlib import Path

import torch

from cdpc.baselines import correspondence as corr
from cdpc.baselines.correspondence import CorrespondenceResult, checkpoint_iterations, checkpoint_path  # noqa: F401
from cdpc.config import CMDParams
from cdpc.data import SourceDataset, TargetDataset

CMDResult = CorrespondenceResult
LOG_COLUMNS = ("discriminator", "adversarial", "dynamics", "action_cycle")


def train_cmd(target: TargetDataset, source: SourceDataset, source_model, settings: CMDParams, *, seed: int,
              out_dir: str | Path, progress: bool = True, initial_maps: corr.Maps | None = None) -> CMDResult:
    """Train G, P, H jointly by CMD; checkpoints and the log in `out_dir`; resumes a killed run.

    settings: params `cmd` (source_model_iterations is the caller's, for F_src).
    """
    if not isinstance(settings, CMDParams):
        raise TypeError(f"settings must be the params section cmd (CMDParams), got {type(settings).__name__}")
    parts = corr.training_parts(target, source, source_model, settings, seed=seed, transitions=True,
                                initial_maps=initial_maps)
    maps, discriminator = parts.maps, parts.discriminator
    optimizers = {"maps": corr.adam([p for m in maps.by_name().values() for p in m.parameters()], settings.lr),
                  "discriminator": corr.adam(discriminator.parameters(), settings.lr)}

    def step(global_step: int) -> dict:
        (states, actions, next_states), (source_states, source_actions, source_next) = parts.batches()
        mapped, mapped_next = maps.state_map(states), maps.state_map(next_states)
        mapped_pairs = torch.cat([mapped, mapped_next], dim=-1)
        d_loss = corr.discriminator_update(discriminator, optimizers["discriminator"],
                                           torch.cat([source_states, source_next], dim=-1), mapped_pairs)
        adversarial = corr.adversarial_term(discriminator, mapped_pairs)
        dynamics = parts.dynamics_cycle(mapped, maps.source_action_map(actions), mapped_next)
        cycle = parts.action_cycle(source_actions, actions)
        corr.minimise(optimizers["maps"], settings.adversarial_weight * adversarial
                      + settings.dynamics_weight * dynamics + settings.action_cycle_weight * cycle)
        return {"discriminator": d_loss, "adversarial": adversarial.item(), "dynamics": dynamics.item(),
                "action_cycle": cycle.item()}

    run_id = corr.run_id(settings, seed, target, source, "cmd", initial_maps)
    return corr.run_resumable(out_dir=out_dir, run_id=run_id, maps=maps,
                              modules={**maps.by_name(), "discriminator": discriminator}, optimizers=optimizers,
                              generator=parts.generator, step=step, total_steps=settings.steps,
                              checkpoint_every=settings.checkpoint_every, log_columns=LOG_COLUMNS, desc="cmd",
                              progress=progress)
