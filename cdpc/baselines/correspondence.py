"""What DCC and CMD share: learned per-step correspondences, their losses, and a resumable loop.

Both baselines learn, from unpaired data of the two domains and without any target reward
or preference,

    G : target state  → source state    (state map; unbounded `MLPMap`)
    P : target action → source action   (bounded to the source action box)
    H : source action → target action   (bounded to the target action box)

and then act in the target with the source expert through them:
a_tar = H(π_src(G(s_tar))) (`MappedSourcePolicy`). The source side is fully accessible, so a
forward model F_src is trained first on source data and frozen (`fit_source_model`, as DCC
does); its members' mean is the differentiable source step.

The losses (every one a mean over the batch and the coordinates):

* LSGAN (least squares GAN, as DCC/CycleGAN's `GANLoss(use_lsgan=True)`):
  discriminator ½·[(D(real) − 1)² + D(fake)²], generator (D(fake) − 1)².
* dynamics cycle (DCC's L1): |F_src(G(s), P(a)) − G(s′)| over target transitions (s, a, s′),
  each source coordinate divided by its standard deviation in the source data, so that a
  coordinate of large units (a velocity) does not outweigh one of small units (an angle).
* action cycle (L1): |P(H(a_src)) − a_src| + |H(P(a_tar)) − a_tar|, each divided by the half
  width of its action box.

The training loop (`run_resumable`, on `cdpc.resume` as the decoder's is): checkpoints of the
maps at step 0 and every `checkpoint_every` steps, a training-state file written with them
(weights, optimisers, the sampling generator, the log), so a killed run resumes where its
last checkpoint was and finishes bit-identical to an uninterrupted run; a `training_log.csv`;
a tqdm bar. Every random draw comes from one seeded generator.

Reward firewall: `check_target` refuses any target dataset but the learner's `TargetDataset`.
"""

from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import torch
from torch import nn
from tqdm.auto import tqdm

from cdpc.data import SourceDataset, TargetDataset
from cdpc.models import EnsembleDynamics, MLPMap, Normalizer, dynamics_normalizers, train_dynamics
from cdpc.resume import LOG_FILE, checkpoint_file, checkpoint_steps, resume_or_start, write_log, write_state
from cdpc.rollouts import LockstepPolicy

MAP_NAMES = ("state_map", "source_action_map", "target_action_map")


# ---------------------------------------------------------------------- the source model


def fit_source_model(source: SourceDataset, *, members: int = 1, hidden: int = 256, layers: int = 3,
                     iterations: int = 5000, batch_size: int = 32, seed: int, progress: bool = True,
                     lr: float = 1e-3) -> EnsembleDynamics:
    """F_src: an ensemble trained on source transitions, returned frozen (eval, no grads).

    DCC trains its forward model first on source data (lr 1e-3, batch 32) and freezes it.
    """
    if not isinstance(source, SourceDataset):
        raise TypeError(f"source must be a SourceDataset, got {type(source).__name__}")
    transitions = source.transitions
    torch.manual_seed(seed)
    model = EnsembleDynamics(source.observations.shape[1], source.actions.shape[1], members=members, hidden=hidden,
                             layers=layers, **dynamics_normalizers(transitions))
    train_dynamics(model, transitions, iterations=iterations, batch_size=batch_size, lr=lr, seed=seed,
                   progress=progress)
    return model.eval().requires_grad_(False)


def source_step(source_model: nn.Module) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The frozen model's differentiable step (s [B, d], a [B, a]) → s′ [B, d]: the members' mean."""
    source_model.eval().requires_grad_(False)
    return lambda states, actions: source_model(states, actions).mean(0)


# ---------------------------------------------------------------------- losses


def lsgan_discriminator_loss(real_scores: torch.Tensor, fake_scores: torch.Tensor) -> torch.Tensor:
    """½·[mean (D(real) − 1)² + mean D(fake)²]."""
    return 0.5 * (((real_scores - 1.0) ** 2).mean() + (fake_scores ** 2).mean())


def lsgan_generator_loss(fake_scores: torch.Tensor) -> torch.Tensor:
    """mean (D(fake) − 1)²: the maps try to make their outputs score as real."""
    return ((fake_scores - 1.0) ** 2).mean()


def dynamics_cycle_loss(step: Callable, mapped_states: torch.Tensor, mapped_actions: torch.Tensor,
                        mapped_next_states: torch.Tensor, scale: torch.Tensor | None = None) -> torch.Tensor:
    """mean |F_src(G(s), P(a)) − G(s′)| (/ scale per coordinate when given)."""
    difference = step(mapped_states, mapped_actions) - mapped_next_states
    if scale is not None:
        difference = difference / scale
    return difference.abs().mean()


def action_cycle_loss(source_action_map: nn.Module, target_action_map: nn.Module, source_actions: torch.Tensor,
                      target_actions: torch.Tensor, source_scale: torch.Tensor | None = None,
                      target_scale: torch.Tensor | None = None) -> torch.Tensor:
    """mean |P(H(a_src)) − a_src| + mean |H(P(a_tar)) − a_tar| (/ scales when given)."""
    source_error = source_action_map(target_action_map(source_actions)) - source_actions
    target_error = target_action_map(source_action_map(target_actions)) - target_actions
    if source_scale is not None:
        source_error = source_error / source_scale
    if target_scale is not None:
        target_error = target_error / target_scale
    return source_error.abs().mean() + target_error.abs().mean()


# ---------------------------------------------------------------------- maps and data


def check_target(target) -> None:
    """The reward firewall: a learner's target data is the reward-free `TargetDataset` only."""
    if not isinstance(target, TargetDataset):
        raise TypeError(f"target must be the learner's TargetDataset (the reward firewall), got "
                        f"{type(target).__name__}")


def action_bounds(dataset) -> tuple[np.ndarray, np.ndarray]:
    """The action box of the dataset's env if it is one of the study's, else the data's range."""
    from cdpc.envs import make_env

    try:
        env = make_env(dataset.env_id)
    except KeyError:
        actions = np.asarray(dataset.actions, dtype=np.float64)
        return actions.min(axis=0), actions.max(axis=0)
    try:
        return np.asarray(env.action_space.low, np.float64), np.asarray(env.action_space.high, np.float64)
    finally:
        env.close()


@dataclass
class Maps:
    """G, P, H of one run, with the statistics the losses use."""

    state_map: MLPMap
    source_action_map: MLPMap
    target_action_map: MLPMap
    source_state_scale: torch.Tensor
    source_action_scale: torch.Tensor
    target_action_scale: torch.Tensor

    def by_name(self) -> dict[str, MLPMap]:
        return {name: getattr(self, name) for name in MAP_NAMES}


def new_maps(target: TargetDataset, source: SourceDataset, hidden: tuple[int, ...], action_hidden: tuple[int, ...],
             seed: int) -> Maps:
    """Untrained G, P, H with the data's statistics and the domains' action boxes, from `seed`."""
    source_low, source_high = action_bounds(source)
    target_low, target_high = action_bounds(target)
    source_states = Normalizer.from_data(source.observations)
    torch.manual_seed(seed)
    state_map = MLPMap(target.observations.shape[1], source.observations.shape[1], hidden=hidden,
                       in_normalizer=Normalizer.from_data(target.observations), out_normalizer=source_states)
    source_action_map = MLPMap(target.actions.shape[1], source.actions.shape[1], hidden=action_hidden,
                               low=source_low, high=source_high,
                               in_normalizer=Normalizer.from_data(target.actions))
    target_action_map = MLPMap(source.actions.shape[1], target.actions.shape[1], hidden=action_hidden,
                               low=target_low, high=target_high,
                               in_normalizer=Normalizer.from_data(source.actions))
    half_width = lambda low, high: torch.as_tensor(0.5 * (high - low), dtype=torch.float32)  # noqa: E731
    return Maps(state_map, source_action_map, target_action_map, source_states.std.clone(),
                half_width(source_low, source_high), half_width(target_low, target_high))


def new_discriminator(source: SourceDataset, hidden: tuple[int, ...], transitions: bool) -> MLPMap:
    """A small MLP scoring source states (or (s, s′) pairs): real ≈ 1, mapped ≈ 0 (LSGAN)."""
    normalizer = Normalizer.from_data(source.observations)
    if transitions:
        normalizer = Normalizer(2 * normalizer.dim, normalizer.mean.repeat(2), normalizer.std.repeat(2))
    return MLPMap(normalizer.dim, 1, hidden=hidden, in_normalizer=normalizer)


class TransitionSampler:
    """Batches of (s, a, s′) rows of a dataset, drawn with the training loop's generator."""

    def __init__(self, dataset):
        transitions = dataset.transitions
        self.states = torch.as_tensor(np.array(transitions.states), dtype=torch.float32)
        self.actions = torch.as_tensor(np.array(transitions.actions), dtype=torch.float32)
        self.next_states = torch.as_tensor(np.array(transitions.next_states), dtype=torch.float32)

    def sample(self, batch_size: int, generator: torch.Generator):
        rows = torch.randint(len(self.states), (batch_size,), generator=generator)
        return self.states[rows], self.actions[rows], self.next_states[rows]


def set_trainable(modules, trainable: bool) -> None:
    for module in modules:
        module.requires_grad_(trainable)


# ---------------------------------------------------------------------- the result


@dataclass
class CorrespondenceResult:
    """The trained maps (eval mode) and the per-step training log."""

    state_map: MLPMap
    source_action_map: MLPMap
    target_action_map: MLPMap
    log: pd.DataFrame


def checkpoint_path(out_dir: str | Path, step: int, name: str = "state_map") -> Path:
    """out_dir/checkpoints/<name>_XXXXX.pt; name: state_map, source_action_map or target_action_map."""
    if name not in MAP_NAMES:
        raise ValueError(f"name must be one of {', '.join(MAP_NAMES)}, got {name!r}")
    return checkpoint_file(out_dir, name, step)


def checkpoint_iterations(out_dir: str | Path) -> list[int]:
    """The global steps of the state-map checkpoints in `out_dir`, ascending (0 = untrained)."""
    return checkpoint_steps(out_dir, "state_map")


def load_result(out_dir: str | Path) -> CorrespondenceResult:
    """The final maps and log a finished run left in `out_dir`."""
    out_dir = Path(out_dir)
    maps = {name: MLPMap.load(out_dir / f"{name}.pt").eval() for name in MAP_NAMES}
    return CorrespondenceResult(**maps, log=pd.read_csv(out_dir / LOG_FILE))


# ---------------------------------------------------------------------- the resumable loop


def run_resumable(*, out_dir: str | Path, run_id: dict, maps: Maps, modules: dict[str, nn.Module],
                  optimizers: dict[str, torch.optim.Optimizer], generator: torch.Generator,
                  step: Callable[[int], dict], total_steps: int, checkpoint_every: int, log_columns: tuple[str, ...],
                  desc: str, progress: bool) -> CorrespondenceResult:
    """Run `step(global_step) -> {column: float}` for every step not done yet; checkpoint; finish.

    modules: everything with weights that changes (the maps and the discriminators), by name.
    A training state whose run_id matches (settings, seed, data sizes) is resumed; otherwise
    the run starts afresh and stale checkpoints are removed.
    """
    out_dir = Path(out_dir)
    (out_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    log, start = resume_or_start(out_dir, run_id, modules=modules, optimizers=optimizers, generator=generator,
                                 stale="*.pt", save_start=lambda: _save_maps(out_dir, maps, 0))

    for module in modules.values():
        module.train()
    bar = tqdm(range(start, total_steps), desc=desc, disable=not progress, initial=start, total=total_steps)
    for global_step in bar:
        row = step(global_step)
        log.append({"step": global_step + 1, **row})
        if progress and global_step % 50 == 0:
            bar.set_postfix({k: f"{v:.3g}" for k, v in row.items() if k != "phase"})
        done = global_step + 1
        if done % checkpoint_every == 0 or done == total_steps:
            _save_maps(out_dir, maps, done)
            write_state(out_dir, run_id, modules=modules, optimizers=optimizers, generator=generator, log=log,
                        step=done)

    for name, module in maps.by_name().items():
        module.eval().save(out_dir / f"{name}.pt")
    return CorrespondenceResult(**maps.by_name(), log=write_log(out_dir / LOG_FILE, log, ("step", *log_columns)))


def _save_maps(out_dir: Path, maps: Maps, step: int) -> None:
    for name, module in maps.by_name().items():
        training = module.training
        module.eval().save(checkpoint_path(out_dir, step, name))
        module.train(training)


# ---------------------------------------------------------------------- acting through the maps


class MappedSourcePolicy(LockstepPolicy):
    """π_src acting in the target through the maps: a_tar = H(π_src(G(s_tar))), deterministic.

    Callable on one observation [d_tar] or a batch [B, d_tar] (numpy); returns numpy actions.
    Stateless, so every evaluation episode acts in one batch (`cdpc.rollouts`).
    """

    def __init__(self, source_expert, state_map: MLPMap, target_action_map: MLPMap):
        self.source_expert = source_expert
        self.state_map = state_map.eval()
        self.target_action_map = target_action_map.eval()

    def act(self, observations: np.ndarray, episodes: np.ndarray) -> np.ndarray:
        return self(observations)

    @torch.no_grad()
    def __call__(self, observation) -> np.ndarray:
        from cdpc.experts import policy_actions

        observation = np.asarray(observation, dtype=np.float32)
        single = observation.ndim == 1
        batch = torch.as_tensor(observation[None] if single else observation)
        source_states = self.state_map(batch)
        source_actions = policy_actions(self.source_expert, source_states, deterministic=True).cpu()
        actions = self.target_action_map(source_actions).numpy().astype(np.float64)
        return actions[0] if single else actions


# ---------------------------------------------------------------------- one run's parts


@dataclass
class TrainingParts:
    """What a DCC or CMD step needs: the maps, the discriminator, the frozen source step, batches, the generator."""

    maps: Maps
    discriminator: MLPMap
    step: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    target_batches: TransitionSampler
    source_batches: TransitionSampler
    generator: torch.Generator
    batch_size: int

    def batches(self):
        """One target batch (s, a, s′) and one source batch (s, a, s′), unpaired."""
        return (self.target_batches.sample(self.batch_size, self.generator),
                self.source_batches.sample(self.batch_size, self.generator))

    def dynamics_cycle(self, states, actions, next_states) -> torch.Tensor:
        """The dynamics cycle of mapped target transitions, in units of the source data's spread."""
        return dynamics_cycle_loss(self.step, states, actions, next_states, self.maps.source_state_scale)

    def action_cycle(self, source_actions, target_actions) -> torch.Tensor:
        maps = self.maps
        return action_cycle_loss(maps.source_action_map, maps.target_action_map, source_actions, target_actions,
                                 maps.source_action_scale, maps.target_action_scale)


def training_parts(target: TargetDataset, source: SourceDataset, source_model: nn.Module, settings, *, seed: int,
                   transitions: bool, initial_maps: Maps | None = None) -> TrainingParts:
    """Check the inputs (firewall first), then build untrained maps, discriminator and samplers from `seed`.

    settings: params dcc or cmd (the widths and the batch size); transitions: the discriminator
    scores (s, s′) pairs (CMD) rather than states (DCC).

    initial_maps: start from (a copy of) these maps instead of a random initialisation — for
    diagnostics only (`permuted.PermutedCheck` starts near the known truth).
    """
    check_target(target)
    if not isinstance(source, SourceDataset):
        raise TypeError(f"source must be a SourceDataset, got {type(source).__name__}")
    if getattr(source_model, "state_dim", source.observations.shape[1]) != source.observations.shape[1] or \
            getattr(source_model, "action_dim", source.actions.shape[1]) != source.actions.shape[1]:
        raise ValueError(f"source_model must map source states of dim {source.observations.shape[1]} and actions "
                         f"of dim {source.actions.shape[1]}")
    maps = new_maps(target, source, tuple(settings.hidden), tuple(settings.action_hidden), seed) \
        if initial_maps is None else copy.deepcopy(initial_maps)
    discriminator = new_discriminator(source, settings.discriminator_hidden, transitions=transitions)
    return TrainingParts(maps, discriminator, source_step(source_model), TransitionSampler(target),
                         TransitionSampler(source), torch.Generator().manual_seed(seed), settings.batch_size)


def discriminator_update(discriminator: nn.Module, optimizer: torch.optim.Optimizer, real: torch.Tensor,
                         fake: torch.Tensor) -> float:
    """One LSGAN step of the discriminator on real source inputs vs (detached) mapped ones."""
    loss = lsgan_discriminator_loss(discriminator(real), discriminator(fake.detach()))
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item()


def adversarial_term(discriminator: nn.Module, fake: torch.Tensor) -> torch.Tensor:
    """The maps' LSGAN loss through a discriminator whose weights gather no gradient."""
    set_trainable([discriminator], False)
    try:
        return lsgan_generator_loss(discriminator(fake))
    finally:
        set_trainable([discriminator], True)


def minimise(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def content_hash(dataset) -> str:
    """SHA-256 of a dataset's observations, actions and episode lengths: which data a run saw."""
    digest = hashlib.sha256()
    for array in (dataset.observations, dataset.actions, dataset.episode_lengths):
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


# The keys of params `dcc` / `cmd` a training state is matched by, in the order its run id holds
# them: the shared ones, then the method's schedule. F_src's steps are not among them (it is
# trained before, and handed in).
SHARED_KEYS = ("batch_size", "lr", "adversarial_weight", "dynamics_weight", "action_cycle_weight", "checkpoint_every",
               "hidden", "action_hidden", "discriminator_hidden")
SCHEDULE_KEYS = {"dcc": ("rounds", "steps_per_round"), "cmd": ("steps",)}


def run_id(settings, seed: int, target: TargetDataset, source: SourceDataset, method: str,
           initial_maps: Maps | None = None) -> dict:
    """What must match for a training state to be resumed: method, settings, seed, the data, the start.

    settings: params `dcc` (DCCParams) or `cmd` (CMDParams), as `method` says.
    """
    start = None
    if initial_maps is not None:
        digest = hashlib.sha256()
        for module in initial_maps.by_name().values():
            for tensor in module.state_dict().values():
                digest.update(tensor.detach().cpu().numpy().tobytes())
        start = digest.hexdigest()
    keys = (*SHARED_KEYS, *SCHEDULE_KEYS[method])
    return {"method": method, "settings": {key: getattr(settings, key) for key in keys}, "seed": seed,
            "target": content_hash(target), "source": content_hash(source), "initial_maps": start}


def adam(parameters, lr: float) -> torch.optim.Adam:
    """Adam with β1 = 0.5, the usual choice for adversarial training (CycleGAN, DCC)."""
    return torch.optim.Adam(parameters, lr=lr, betas=(0.5, 0.999))
