"""Training the state decoder φθ⁻¹ by preference consistency (Eq. 5, Alg. 1 of the paper).

One Adam step, in the order the paper writes it:

1. draw `batch_pairs` labelled pairs (τ_i, τ_j, y) of D_tar trajectories;
2. decode both trajectories of every pair with the LSTM decoder → source states;
3. L_pref: Bradley–Terry loss on the (discounted) source returns of the decoded pairs;
4. L_dcc: on `dcc_transitions` decoded transitions (φ⁻¹(s), φ⁻¹(s′)) of those trajectories,
   a ~ π_src(φ⁻¹(s)), the source step T_src(φ⁻¹(s), a) against φ⁻¹(s′), with the true
   simulator (`cdpc.envs.simulate`) or a learned source dynamics model;
5. L_rec: the encoder φω maps the decoded states back to the target states;
6. L_total = L_pref + β1·L_dcc + β2·L_rec; one step on decoder *and* encoder (the authors'
   code left the encoder's step commented out).

`use_preferences=False` is the ablation of Fig. 7: the same loop without step 3.

The source return of a decoded trajectory is `cdpc.returns.decoded_source_return`, the
function the planner's score uses too: what the decoder is trained to rank is exactly what
the planner maximises.

Checkpoints: the decoder at iteration 0 (untrained) and every `checkpoint_every` iterations
(the curve of Fig. 6), plus a resumable training state; a killed run resumes where it was.
No target reward is read here (reward firewall): the inputs are the learner's view of
D_tar and the preference labels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from cdpc import losses
from cdpc.config import DCC_FORMS, DecoderParams
from cdpc.data import PaddedEpisodes, PreferenceLabels, TargetDataset
from cdpc.models import Normalizer, StateDecoder, StateEncoder
from cdpc.returns import decoded_source_return
from cdpc.resume import LOG_FILE, checkpoint_file, checkpoint_steps, resume_or_start, write_log, write_state

LOG_COLUMNS = ("iteration", "loss", "pref", "dcc", "rec", "batch_pref_accuracy")


@dataclass(frozen=True)
class SourceSide:
    """What decoder training knows of the source domain (all of it is accessible).

    reward(states, actions, next_states) -> rewards: batched torch source reward;
    policy(states [B, d_src], generator) -> actions [B, a_src]: π_src, sampling its noise from
    the training loop's generator (so a resumed run draws the same actions);
    step(states, actions) -> next states [B, d_src]: the true simulator (a constant, not
    differentiated) for dcc_form "simulator", or a differentiable learned model for "model".
    """

    reward: Callable
    policy: Callable[[torch.Tensor, torch.Generator], torch.Tensor]
    step: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    state_dim: int
    action_dim: int
    state_normalizer: Normalizer


def source_side(pair, source_expert, source_states, dcc_form: str, source_dynamics=None) -> SourceSide:
    """The SourceSide of a domain pair: its torch reward, π_src (SB3 SAC, sampled), and the step.

    source_states: source observations (e.g. the source dataset's) for the decoder's output
    statistics. dcc_form "simulator" steps the true source simulator (`cdpc.envs.simulate`);
    "model" uses `source_dynamics` (an EnsembleDynamics trained on source data, frozen; the
    members' mean), differentiable in its inputs.
    """
    from cdpc.envs.simulate import simulate
    from cdpc.experts import policy_actions

    if dcc_form not in DCC_FORMS:
        raise ValueError(f"dcc_form must be one of {', '.join(DCC_FORMS)}, got {dcc_form!r}")

    def policy(states: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        return policy_actions(source_expert, states, deterministic=False, generator=generator)

    if dcc_form == "simulator":
        def step(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
            return simulate(pair.source_id, states, actions)
    else:
        if source_dynamics is None:
            raise ValueError("dcc_form 'model' needs source_dynamics (the learned source model)")
        source_dynamics.eval().requires_grad_(False)  # frozen: only the decoder learns

        def step(states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
            return source_dynamics(states, actions).mean(0)

    return SourceSide(reward=pair.source_reward, policy=policy, step=step, state_dim=pair.source_obs_dim,
                      action_dim=pair.source_act_dim, state_normalizer=Normalizer.from_data(source_states))


def new_decoder(dataset: TargetDataset, source_state_normalizer: Normalizer, settings: DecoderParams,
                seed: int) -> tuple[StateDecoder, StateEncoder]:
    """Decoder and encoder with the data's statistics, initialised from `seed`."""
    target_normalizer = Normalizer.from_data(dataset.observations)
    torch.manual_seed(seed)
    decoder = StateDecoder(dataset.observations.shape[1], source_state_normalizer.dim, hidden=settings.hidden,
                           dropout=settings.dropout, target_normalizer=target_normalizer,
                           source_normalizer=_copy(source_state_normalizer))
    encoder = StateEncoder(source_state_normalizer.dim, dataset.observations.shape[1],
                           source_normalizer=_copy(source_state_normalizer), target_normalizer=_copy(target_normalizer))
    return decoder, encoder


def _copy(normalizer: Normalizer) -> Normalizer:
    return Normalizer(normalizer.dim, normalizer.mean.clone(), normalizer.std.clone(), normalizer.min_std)


def _run_settings(settings: DecoderParams, use_preferences: bool) -> dict:
    """The settings a training state is matched by: the section's keys with use_preferences
    before hidden and dropout (the order a state file has always held them in)."""
    values = asdict(settings)
    model = {name: values.pop(name) for name in ("hidden", "dropout")}
    return {**values, "use_preferences": use_preferences, **model}


def checkpoint_path(out_dir: str | Path, iteration: int) -> Path:
    return checkpoint_file(out_dir, "decoder", iteration)


def checkpoint_iterations(out_dir: str | Path) -> list[int]:
    """The iterations of the decoder checkpoints in `out_dir`, ascending (0 = untrained)."""
    return checkpoint_steps(out_dir, "decoder")


def train_decoder(dataset: TargetDataset, labels: PreferenceLabels, source: SourceSide, settings: DecoderParams,
                  out_dir: str | Path, *, seed: int, use_preferences: bool = True, progress: bool = True) -> Path:
    """Train φθ⁻¹ (and φω) by Eq. 5; write checkpoints to `out_dir`; return the final decoder's path.

    labels: the *training* pairs (`PreferenceLabels.train()`), indexing D_tar's episodes.
    use_preferences: False for the ablation without L_pref (the decoder variant no_pref, Fig. 7).
    Resumes from `out_dir`'s training state if one with the same settings and seed exists.
    """
    if not isinstance(dataset, TargetDataset):
        raise TypeError(f"dataset must be the learner's TargetDataset (the reward firewall), got "
                        f"{type(dataset).__name__}")
    if len(labels) == 0:
        raise ValueError("labels holds no pairs: decoder training needs labelled training pairs")
    if labels.n_trajectories > dataset.n_episodes:
        raise ValueError(f"the labels index {labels.n_trajectories} trajectories, D_tar has {dataset.n_episodes}")
    out_dir = Path(out_dir)
    (out_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
    run_id = {"settings": _run_settings(settings, use_preferences), "seed": seed, "pairs": labels.content_hash(),
              "episodes": dataset.n_episodes, "transitions": dataset.n_transitions}

    episodes = PaddedEpisodes(dataset)
    decoder, encoder = new_decoder(dataset, source.state_normalizer, settings, seed)
    parameters = list(decoder.parameters()) + list(encoder.parameters())
    optimizer = torch.optim.Adam(parameters, lr=settings.lr)
    generator = torch.Generator().manual_seed(seed)  # pairs, transitions and π_src's noise
    target_scale = decoder.target_normalizer.std
    first, second = torch.as_tensor(np.array(labels.first)), torch.as_tensor(np.array(labels.second))
    label = torch.as_tensor(np.array(labels.label), dtype=torch.float32)
    modules, optimizers = {"decoder": decoder, "encoder": encoder}, {"optimizer": optimizer}
    log, start = resume_or_start(out_dir, run_id, modules=modules, optimizers=optimizers, generator=generator,
                                 stale="decoder_*.pt", save_start=lambda: decoder.save(checkpoint_path(out_dir, 0)))

    decoder.train()
    bar = tqdm(range(start, settings.iterations), desc="decoder", disable=not progress,
               initial=start, total=settings.iterations)
    for iteration in bar:
        rows = torch.randint(len(first), (settings.batch_pairs,), generator=generator)
        trajectories = torch.cat([first[rows], second[rows]])  # [2B]
        target = episodes.observations[trajectories]  # [2B, T+1, d_tar]
        mask = episodes.mask[trajectories]  # [2B, T]
        decoded = decoder(target)  # [2B, T+1, d_src]

        returns = decoded_source_return(decoded, source.reward, source.action_dim, settings.gamma, mask)
        returns_first, returns_second = returns.chunk(2)
        pref = losses.preference_loss(returns_first, returns_second, label[rows])

        # L_dcc on a subsample of the batch's real transitions
        where = mask.nonzero()
        pick = torch.randperm(len(where), generator=generator)[: settings.dcc_transitions]
        b, t = where[pick, 0], where[pick, 1]
        now, after = decoded[b, t], decoded[b, t + 1]
        source_actions = source.policy(now.detach(), generator)
        if settings.dcc_form == "simulator":
            dcc = losses.dcc_loss_simulator(now, after, source_actions, source.step)
        else:
            dcc = losses.dcc_loss_model(now, after, source_actions, source.step)

        rec = losses.reconstruction_loss(encoder(decoded[b, t]), target[b, t], scale=target_scale)
        loss = losses.total_loss(pref, dcc, rec, beta_dcc=settings.beta_dcc, beta_rec=settings.beta_rec,
                                 use_preferences=use_preferences)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

        decided = label[rows] != 0.5
        agree = ((returns_first > returns_second) == (label[rows] == 1))[decided].float().mean()
        log.append({"iteration": iteration + 1, "loss": loss.item(), "pref": pref.item(), "dcc": dcc.item(),
                    "rec": rec.item(), "batch_pref_accuracy": agree.item() if decided.any() else float("nan")})
        if progress and iteration % 10 == 0:
            bar.set_postfix(pref=f"{pref.item():.3f}", dcc=f"{dcc.item():.3f}", rec=f"{rec.item():.3f}")
        done = iteration + 1
        if done % settings.checkpoint_every == 0 or done == settings.iterations:
            decoder.eval()
            decoder.save(checkpoint_path(out_dir, done))
            decoder.train()
            write_state(out_dir, run_id, modules=modules, optimizers=optimizers, generator=generator, log=log,
                        step=done)

    decoder.eval()
    final = out_dir / "decoder.pt"
    decoder.save(final)
    encoder.eval().save(out_dir / "encoder.pt")
    write_log(out_dir / LOG_FILE, log, LOG_COLUMNS)
    return final
