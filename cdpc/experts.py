"""Expert policies: SAC trained in every source and target env of the study.

Two kinds of expert are needed (DESIGN.md, issue 4):
  * the source expert pi_src, which L_dcc queries for actions in the source domain;
  * the target expert, which generates the expert part of the target dataset D_tar
    (sampled stochastically there) and serves as the performance reference.

Both are stable-baselines3 SAC with the paper's settings (App. C.2: batch 128,
lr 3e-4 for Q, policy and alpha, 256x256 networks).

Training is a loop of short `learn` calls, so that between them we can
  1. evaluate on a separate env (deterministic actions, fixed seeds) -> learning_curve.csv,
  2. write a checkpoint (model + replay buffer + state.json) -> resumable after a kill.

Layout after `train_expert`:
  out_dir/expert.zip            the final model (load it with `load_expert`)
  out_dir/learning_curve.csv    step, return_mean, return_std
  work_dir/<identity digest>/   one folder per identity (env, seed, settings), never shared:
    state.json                  the last checkpoint: identity, steps done, curve so far
    model_<step>.zip, replay_buffer_<step>.pkl   (each with a .sha256 content hash)
    finished/<steps>/           expert.zip and learning_curve.csv of each finished total

Every file is byte-deterministic (no timings, fixed zip dates), so a retrain or a resume
gives the same DVC hash and nothing downstream reruns. The checkpoint is crash-safe: the
model and buffer files carry their step in their names, and state.json (written atomically,
last) says which ones belong together; the orphans are removed by the next checkpoint.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from tqdm import tqdm  # plain text bar: readable in logs and in papermill's captured stderr

from cdpc import rollouts
from cdpc.config import SACParams
from cdpc.envs import make_env
from cdpc.io import read_bytes_verified, verify_file, write_bytes_verified, write_text
from cdpc.sb3_resume import load_sac_checkpoint, normalised_zip, read_manifest, sb3_zip_bytes, write_sac_checkpoint
from cdpc.threads import torch_threads

# Evaluation episodes are reset with seeds far from the training seed, so the eval env never
# replays the training env's initial states and never touches its RNG.
EVAL_SEED_OFFSET = 1_000_003

# Training episodes start from seeds at or above this, away from every evaluation (see
# `training_reset_seed`).
TRAINING_RESET_SEED_BASE = 3_000_000_000

CHECKPOINT_DIR = "checkpoint"
CHECKPOINT_FORMAT = "cdpc-sac-checkpoint/2"  # exact resumption; format 1 (reseeded resumes) is not resumed
FINISHED_DIR = "finished"
STATE_FILE = "state.json"
CURVE_FILE = "learning_curve.csv"
MODEL_FILE = "expert.zip"
CURVE_COLUMNS = ("step", "return_mean", "return_std")


# --------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------


@dataclass
class ExpertReport:
    """What one `train_expert` call produced (its wall time is the stage runner's to log)."""

    env_id: str
    steps: int
    return_mean: float
    return_std: float
    resumed_from_step: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --------------------------------------------------------------------------------------
# Using an expert
# --------------------------------------------------------------------------------------


def save_expert(model: SAC, path: str | Path) -> None:
    """Write `model` as an expert.zip `load_expert` accepts: deterministic bytes, content hash beside."""
    write_bytes_verified(path, sb3_zip_bytes(model, _UNSAVED))


def load_expert(path: str | Path, device: str = "auto") -> SAC:
    """Load a SAC expert saved by `train_expert` (its expert.zip), without an env."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no expert model at {path} (expected the expert.zip of train_expert)")
    verify_file(path)  # CorruptFileError: one line naming the file and the stage that remakes it
    try:
        return SAC.load(path, device=device)
    except Exception as err:  # zipfile.BadZipFile, EOFError, pickle errors...
        raise RuntimeError(f"cannot load the expert model {path}: {err!r} (is the file truncated?)") from err


def expert_policy(
    model: SAC, deterministic: bool, seed: int | None = None
) -> rollouts.Stateless | Callable[[np.ndarray], np.ndarray]:
    """The expert as a plain function obs -> action (one obs, or a batch of obs).

    deterministic=True gives the mean action (evaluation), as a `cdpc.rollouts.Stateless` policy
    (also callable on one obs). deterministic=False samples from
    SAC's squashed Gaussian, as the target dataset's expert part does (DESIGN.md).

    Without a seed, stochastic sampling uses torch's global RNG (as SB3's `predict` does).
    With a seed, the noise comes from a private generator, so the actions are reproducible
    whatever else in the process draws random numbers.
    """
    if deterministic:  # memoryless: every evaluation episode can act in one batch (cdpc.rollouts)
        return rollouts.Stateless(lambda observations: model.predict(observations, deterministic=True)[0])
    if seed is None:

        def act(obs: np.ndarray) -> np.ndarray:
            action, _ = model.predict(obs, deterministic=False)
            return action

        return act

    policy = model.policy
    generator = torch.Generator(device=policy.device).manual_seed(int(seed))

    def act_seeded(obs: np.ndarray) -> np.ndarray:
        obs_tensor, vectorized = policy.obs_to_tensor(obs)
        action = policy_actions(model, obs_tensor, deterministic=False, generator=generator).cpu().numpy()
        return action if vectorized else action[0]

    return act_seeded


@torch.no_grad()
def policy_actions(model: SAC, observations: torch.Tensor, *, deterministic: bool,
                   generator: torch.Generator | None = None) -> torch.Tensor:
    """The expert's actions for a batch of observations [B, d], in env units, as a torch tensor.

    For losses that query pi_src at decoded states (L_dcc): no numpy round trip. Stochastic
    actions sample SAC's squashed Gaussian with `generator` (on the policy's device).
    """
    policy = model.policy
    observations = observations.to(policy.device, torch.float32)
    mean, log_std, _ = policy.actor.get_action_dist_params(observations)
    if deterministic:
        squashed = torch.tanh(mean)
    else:
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        squashed = torch.tanh(mean + log_std.exp() * noise)  # in [-1, 1], like SB3's SAC
    low = torch.as_tensor(model.action_space.low, dtype=squashed.dtype, device=squashed.device)
    high = torch.as_tensor(model.action_space.high, dtype=squashed.dtype, device=squashed.device)
    return low + 0.5 * (squashed + 1.0) * (high - low)  # SB3's unscale_action


def evaluate_returns(
    policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int, seed: int, *,
    env_kwargs: dict | None = None, progress: str | None = None,
) -> np.ndarray:
    """Undiscounted true returns of `policy` in a fresh `env_id`, episode i reset with seed + i.

    A `cdpc.rollouts.LockstepPolicy` runs every episode together; a plain policy one episode
    after another, reset before each with `reset(seed)` if it has one. env_kwargs go to
    gym.make (e.g. max_episode_steps); progress: a bar's label (None: no bar).
    Evaluation may read the true reward: it measures, it does not learn (reward firewall).
    """
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    return rollouts.episode_returns(policy, lambda: make_env(env_id, **(env_kwargs or {})),
                                    range(seed, seed + episodes), progress=progress)


# --------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------


class _TqdmSteps(BaseCallback):
    """Advance a tqdm bar by one per environment step (SB3's own bar needs `rich`)."""

    def __init__(self, bar) -> None:
        super().__init__()
        self.bar = bar

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True


@contextmanager
def _torch_threads(device: str, threads: int) -> Iterator[None]:
    """`threads` intra-op threads on CPU for the duration (cdpc.threads); nothing on CUDA.

    5000 Reacher-3joints steps with the paper's settings took 41-43 s with 1 thread and
    66 s with 2 on the 2-core dev machine (identical results).
    """
    if device != "cpu":
        yield
        return
    with torch_threads(threads):
        yield


def _training_device() -> str:
    return "cuda" if torch.cuda.is_available() else "cpu"


def _sac_identity(sac: SACParams) -> dict[str, Any]:
    """The SAC settings as a checkpoint's identity records them (JSON-plain: net_arch a list of ints)."""
    return {**asdict(sac), "net_arch": [int(width) for width in sac.net_arch]}


def _new_model(env, sac: SACParams, seed: int, device: str) -> SAC:
    """SB3's SAC with params `experts.sac`: one learning rate drives the Q networks, the policy
    and the entropy temperature alpha (SB3's single `learning_rate`)."""
    return SAC(
        "MlpPolicy",
        env,
        learning_rate=sac.learning_rate,
        buffer_size=sac.buffer_size,
        learning_starts=sac.learning_starts,
        batch_size=sac.batch_size,
        tau=sac.tau,
        gamma=sac.gamma,
        train_freq=sac.train_freq,
        gradient_steps=sac.gradient_steps,
        policy_kwargs={"net_arch": list(sac.net_arch)},
        seed=seed,
        device=device,
        verbose=0,
    )


_UNSAVED = ("ep_info_buffer", "ep_success_buffer", "_last_obs", "_last_episode_starts", "_last_original_obs")
"""What SB3 would save of an expert that holds wall-clock times or the episode in progress: left out,
so that the same training gives the same bytes. None of it affects learning: the episode in
progress is restarted at every checkpoint boundary (see `train_expert`)."""


def _restart_hint(ckpt_dir: Path) -> str:
    return f"Delete the folder {ckpt_dir} to start this expert over."


def _curve_text(rows: list[dict[str, float]]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CURVE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def training_reset_seed(seed: int, step: int) -> int:
    """The seed of the training env's reset at checkpoint boundary `step` of learning seed `seed`.

    In [TRAINING_RESET_SEED_BASE, 2**32): apart from every evaluation and validation episode
    (small seeds), from the experts' own evaluation (EVAL_SEED_OFFSET + i) and from D_tar's
    hashed reset seeds (< 2**31), so no expert trains from an initial state it is measured on.
    """
    return TRAINING_RESET_SEED_BASE + (int(seed) * 1_000_003 + int(step)) % 1_000_000_000


def _digest(identity: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def train_expert(
    env_id: str,
    total_steps: int,
    out_dir: Path,
    *,
    sac: SACParams,
    seed: int,
    eval_every: int,
    eval_episodes: int,
    checkpoint_every: int,
    work_dir: Path | None = None,
    progress: bool = True,
    torch_threads: int = 1,
    env_kwargs: dict | None = None,
) -> ExpertReport:
    """Train (or resume training) a SAC expert for `env_id` up to `total_steps` env steps.

    Writes out_dir/expert.zip and out_dir/learning_curve.csv, nothing else. Checkpoints live
    in work_dir (default out_dir/checkpoint), one folder per identity (env id, seed, SAC
    settings, env_kwargs): runs of other settings never destroy each other's, so going back to
    earlier settings (a profile switch) resumes or republishes instead of retraining.

    Exact resumption: at every checkpoint boundary (a multiple of checkpoint_every) an
    uninterrupted run and a resumed one do the same thing, they reseed every RNG and restart
    the episode from `training_reset_seed(seed, step)`, so a run killed anywhere and resumed
    gives the byte-identical expert.zip. The weights, optimisers, alpha and replay buffer come
    back from the checkpoint; the steps since the last boundary are redone.

    torch_threads: intra-op threads on CPU while training (restored afterwards).
    env_kwargs: passed to `make_env` for the training and evaluation envs (e.g. a shorter
    horizon in tests); part of the identity.
    """
    # Check everything cheap before any long compute.
    for name, value in (("total_steps", total_steps), ("eval_every", eval_every),
                        ("eval_episodes", eval_episodes), ("checkpoint_every", checkpoint_every),
                        ("torch_threads", torch_threads)):
        if int(value) <= 0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    out_dir = Path(out_dir)
    env_kwargs = dict(env_kwargs or {})
    identity = {"env_id": env_id, "seed": int(seed), "sac": _sac_identity(sac), "eval_every": int(eval_every),
                "eval_episodes": int(eval_episodes), "checkpoint_every": int(checkpoint_every),
                "env_kwargs": env_kwargs, "format": CHECKPOINT_FORMAT}
    ckpt_dir = Path(work_dir if work_dir is not None else out_dir / CHECKPOINT_DIR) / _digest(identity)
    finished_dir = ckpt_dir / FINISHED_DIR / str(int(total_steps))
    env = make_env(env_id, **env_kwargs)  # unknown env -> KeyError listing the known ones
    env.close()
    if (finished_dir / MODEL_FILE).is_file():  # this very run is done: publish it again
        return _publish(finished_dir, out_dir, env_id, int(total_steps), resumed_from=int(total_steps))

    device = _training_device()
    env = make_env(env_id, **env_kwargs)
    eval_env = make_env(env_id, **env_kwargs)
    try:
        with _torch_threads(device, torch_threads):
            state = read_manifest(ckpt_dir, STATE_FILE, ("identity", "steps", "model_file", "buffer_file", "curve"),
                                  _restart_hint(ckpt_dir))
            if state is not None and state["identity"] != identity:
                raise RuntimeError(f"checkpoint {ckpt_dir} belongs to another run; delete the folder")
            if state is not None and state["steps"] > total_steps:
                print(f"[experts] {env_id}: the checkpoint in {ckpt_dir} is past step {total_steps}; starting over")
                state = None
            if state is None:
                model = _new_model(env, sac, seed, device)
                resumed_from, curve = 0, []
            else:
                model = load_sac_checkpoint(ckpt_dir, STATE_FILE, state, env, device, _restart_hint(ckpt_dir))
                resumed_from, curve = int(state["steps"]), list(state["curve"])
                print(f"[experts] {env_id}: resuming from step {resumed_from} of {ckpt_dir}")

            # A logger without outputs: otherwise every `learn` call below would create an
            # empty /tmp/SB3-<date> folder. The learning curve is our log.
            model.set_logger(Logger(folder=None, output_formats=[]))
            policy = expert_policy(model, deterministic=True)

            def evaluate(step: int) -> None:
                returns = rollouts.sequential_returns(policy, eval_env, range(seed + EVAL_SEED_OFFSET,
                                                                             seed + EVAL_SEED_OFFSET + eval_episodes))
                curve.append({"step": step, "return_mean": float(returns.mean()), "return_std": float(returns.std())})

            steps = resumed_from
            with tqdm(total=total_steps, initial=steps, disable=not progress, unit="step",
                      desc=f"SAC {env_id}", dynamic_ncols=True) as bar:
                callback = _TqdmSteps(bar)
                while steps < total_steps:
                    if steps % checkpoint_every == 0:
                        # A boundary: the same fresh start whether or not the process was
                        # killed since the last one (the ongoing episode is cut here).
                        model.set_random_seed(training_reset_seed(seed, steps))
                        model._last_obs = None  # SB3 then resets the env with the seed above
                    # Learn up to the next evaluation or checkpoint boundary, whichever is first.
                    next_eval = (steps // eval_every + 1) * eval_every
                    next_ckpt = (steps // checkpoint_every + 1) * checkpoint_every
                    target = min(next_eval, next_ckpt, total_steps)
                    model.learn(target - steps, reset_num_timesteps=False, callback=callback,
                                progress_bar=False)
                    steps = model.num_timesteps
                    if steps % eval_every == 0 or steps == total_steps:
                        evaluate(steps)
                    if steps % checkpoint_every == 0:
                        write_sac_checkpoint(ckpt_dir, model, STATE_FILE,
                                             {"identity": identity, "steps": steps, "curve": curve}, _UNSAVED)
            if not curve or curve[-1]["step"] != steps:  # resumed at total_steps: evaluate now
                evaluate(steps)
            # The finished run is kept beside the checkpoint, then published.
            write_bytes_verified(finished_dir / MODEL_FILE, sb3_zip_bytes(model, _UNSAVED))
            write_text(finished_dir / CURVE_FILE, _curve_text(curve))
            return _publish(finished_dir, out_dir, env_id, int(steps), resumed_from=resumed_from)
    finally:
        env.close()
        eval_env.close()


def _publish(finished_dir: Path, out_dir: Path, env_id: str, steps: int, *, resumed_from: int) -> ExpertReport:
    """Copy a finished run's expert.zip and learning curve into out_dir; its report."""
    # Normalised again: a run finished by an earlier version kept the addresses SB3 writes.
    write_bytes_verified(out_dir / MODEL_FILE, normalised_zip(read_bytes_verified(finished_dir / MODEL_FILE)))
    curve_text = (finished_dir / CURVE_FILE).read_text()
    write_text(out_dir / CURVE_FILE, curve_text)
    final = list(csv.DictReader(io.StringIO(curve_text)))[-1]
    return ExpertReport(env_id=env_id, steps=steps, return_mean=float(final["return_mean"]),
                        return_std=float(final["return_std"]), resumed_from_step=resumed_from)
