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

Layout of `out_dir` after `train_expert`:
  expert.zip            the final model (load it with `load_expert`)
  learning_curve.csv    step, return_mean, return_std, wall_seconds
  checkpoint/
    state.json          what the checkpoint is: env id, seed, settings, steps done, curve so far
    model_<step>.zip    the SAC model at that step
    replay_buffer_<step>.pkl

The checkpoint is crash-safe without renaming directories: the model and buffer files
carry their step in their names, and state.json (written atomically, last) says which
ones belong together. A kill while writing leaves the previous state.json pointing at
complete files; the orphans are removed by the next checkpoint.
"""

from __future__ import annotations

import csv
import io
import json
import time
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from tqdm import tqdm  # plain text bar: readable in logs and in papermill's captured stderr

from cdpc.envs import make_env
from cdpc.io import atomic_path, write_json, write_text
from cdpc.threads import torch_threads

# Evaluation episodes are reset with seeds far from the training seed, so the eval env never
# replays the training env's initial states and never touches its RNG.
EVAL_SEED_OFFSET = 1_000_003

CHECKPOINT_DIR = "checkpoint"
STATE_FILE = "state.json"
CURVE_FILE = "learning_curve.csv"
MODEL_FILE = "expert.zip"
CURVE_COLUMNS = ("step", "return_mean", "return_std", "wall_seconds")


# --------------------------------------------------------------------------------------
# Settings and report
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SACSettings:
    """SAC hyper-parameters; the defaults are the paper's (App. C.2) and SB3's otherwise.

    One learning rate drives the Q networks, the policy and the entropy temperature alpha,
    which is what SB3 does with a single `learning_rate`.
    """

    batch_size: int = 128
    learning_rate: float = 3e-4
    net_arch: tuple[int, ...] = (256, 256)
    buffer_size: int = 1_000_000
    learning_starts: int = 1000
    gamma: float = 0.99
    tau: float = 0.005
    train_freq: int = 1
    gradient_steps: int = 1

    def __post_init__(self) -> None:
        # Accept a list for net_arch (it comes back from JSON/YAML as one) but store a tuple,
        # so that settings compare equal and stay hashable.
        object.__setattr__(self, "net_arch", tuple(int(n) for n in self.net_arch))
        positive = ("batch_size", "buffer_size", "train_freq", "gradient_steps")
        for name in positive:
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"SACSettings.{name} must be positive, got {getattr(self, name)!r}")
        if self.learning_starts < 0:
            raise ValueError(f"SACSettings.learning_starts must be >= 0, got {self.learning_starts!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"SACSettings.learning_rate must be positive, got {self.learning_rate!r}")
        if not 0 <= self.gamma <= 1 or not 0 < self.tau <= 1:
            raise ValueError(f"SACSettings needs 0 <= gamma <= 1 and 0 < tau <= 1, got {self.gamma}, {self.tau}")
        if not self.net_arch or min(self.net_arch) <= 0:
            raise ValueError(f"SACSettings.net_arch must be non-empty positive sizes, got {self.net_arch!r}")

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["net_arch"] = list(self.net_arch)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SACSettings":
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown SACSettings keys {sorted(unknown)}; expected some of {sorted(known)}")
        return cls(**data)


@dataclass
class ExpertReport:
    """What one `train_expert` call produced.

    train_seconds sums every session's wall time (this call's and those recorded in the
    checkpoint it resumed from), so the README can report the true cost of an expert.
    """

    env_id: str
    steps: int
    return_mean: float
    return_std: float
    train_seconds: float
    resumed_from_step: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --------------------------------------------------------------------------------------
# Using an expert
# --------------------------------------------------------------------------------------


def load_expert(path: str | Path, device: str = "auto") -> SAC:
    """Load a SAC expert saved by `train_expert` (its expert.zip), without an env."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no expert model at {path} (expected the expert.zip of train_expert)")
    try:
        return SAC.load(path, device=device)
    except Exception as err:  # zipfile.BadZipFile, EOFError, pickle errors...
        raise RuntimeError(f"cannot load the expert model {path}: {err!r} (is the file truncated?)") from err


def expert_policy(
    model: SAC, deterministic: bool, seed: int | None = None
) -> Callable[[np.ndarray], np.ndarray]:
    """The expert as a plain function obs -> action (one obs, or a batch of obs).

    deterministic=True gives the mean action (evaluation). deterministic=False samples from
    SAC's squashed Gaussian, as the target dataset's expert part does (DESIGN.md).

    Without a seed, stochastic sampling uses torch's global RNG (as SB3's `predict` does).
    With a seed, the noise comes from a private generator, so the actions are reproducible
    whatever else in the process draws random numbers.
    """
    if deterministic or seed is None:

        def act(obs: np.ndarray) -> np.ndarray:
            action, _ = model.predict(obs, deterministic=deterministic)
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


def _episode_returns(policy: Callable[[np.ndarray], np.ndarray], env, episodes: int, seed: int,
                     progress: str | None = None) -> np.ndarray:
    """Undiscounted returns of `episodes` episodes in `env`, episode i reset with seed + i."""
    returns = np.zeros(episodes, dtype=np.float64)
    for i in tqdm(range(episodes), desc=progress, disable=progress is None, leave=False):
        obs, _ = env.reset(seed=seed + i)
        if hasattr(policy, "reset"):  # a stateful agent (the MPC planner) starts each episode afresh
            policy.reset(seed + i)
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            returns[i] += float(reward)
            done = terminated or truncated
    return returns


def evaluate_returns(
    policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int, seed: int, *,
    env_kwargs: dict | None = None, progress: str | None = None,
) -> np.ndarray:
    """Undiscounted true returns of `policy` in a fresh `env_id`, episode i reset with seed + i.

    A policy with a `reset(seed)` method is reset before each episode. env_kwargs go to
    gym.make (e.g. max_episode_steps); progress: a bar's label (None: no bar).
    Evaluation may read the true reward: it measures, it does not learn (reward firewall).
    """
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    env = make_env(env_id, **(env_kwargs or {}))
    try:
        return _episode_returns(policy, env, episodes, seed, progress)
    finally:
        env.close()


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


def _new_model(env, sac: SACSettings, seed: int, device: str) -> SAC:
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


def _read_checkpoint_state(ckpt_dir: Path) -> dict[str, Any] | None:
    """state.json of a checkpoint, None if there is none; a clear error if it is unreadable."""
    state_path = ckpt_dir / STATE_FILE
    if not state_path.exists():
        return None
    try:
        state = json.loads(state_path.read_text())
        for key in ("env_id", "seed", "sac", "steps", "model_file", "buffer_file", "curve", "train_seconds"):
            state[key]
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as err:
        raise RuntimeError(
            f"corrupt checkpoint state {state_path}: {err!r}. "
            f"Delete the folder {ckpt_dir} to start this expert over."
        ) from err
    return state


def _load_checkpoint(ckpt_dir: Path, state: dict[str, Any], env, device: str) -> SAC:
    """The SAC model and replay buffer a checkpoint's state.json points to."""
    model_path = ckpt_dir / state["model_file"]
    buffer_path = ckpt_dir / state["buffer_file"]
    for path in (model_path, buffer_path):
        if not path.is_file():
            raise RuntimeError(
                f"checkpoint file {path} named in {ckpt_dir / STATE_FILE} is missing. "
                f"Delete the folder {ckpt_dir} to start this expert over."
            )
    try:
        model = SAC.load(model_path, env=env, device=device)
    except Exception as err:
        raise RuntimeError(
            f"corrupt checkpoint model {model_path}: {err!r}. Delete the folder {ckpt_dir} to start over."
        ) from err
    try:
        model.load_replay_buffer(buffer_path)
        _grow_buffer(model.replay_buffer)
    except Exception as err:
        raise RuntimeError(
            f"corrupt checkpoint replay buffer {buffer_path}: {err!r}. Delete the folder {ckpt_dir} to start over."
        ) from err
    return model


# The per-transition arrays of SB3's ReplayBuffer (all of shape (buffer_size, n_envs, ...)).
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _save_buffer(model: SAC, path: Path) -> None:
    """Pickle the replay buffer with only its filled rows.

    SB3 pickles all buffer_size rows, filled or not: 232 MB for a 1e6 buffer on Reacher
    after 5000 steps. Until the buffer is full, rows from `pos` on are zeros, so we cut them
    off for the save and `_grow_buffer` restores them after loading.
    """
    buffer = model.replay_buffer
    if buffer.full:
        model.save_replay_buffer(path)
        return
    full_arrays = {name: getattr(buffer, name) for name in _BUFFER_ARRAYS if hasattr(buffer, name)}
    try:
        for name, array in full_arrays.items():
            setattr(buffer, name, array[: buffer.pos])
        model.save_replay_buffer(path)
    finally:
        for name, array in full_arrays.items():
            setattr(buffer, name, array)


def _grow_buffer(buffer) -> None:
    """Pad a buffer saved by `_save_buffer` back to buffer_size rows of zeros."""
    for name in _BUFFER_ARRAYS:
        array = getattr(buffer, name, None)
        if array is not None and len(array) < buffer.buffer_size:
            grown = np.zeros((buffer.buffer_size, *array.shape[1:]), dtype=array.dtype)
            grown[: len(array)] = array
            setattr(buffer, name, grown)


def _write_checkpoint(ckpt_dir: Path, model: SAC, state: dict[str, Any]) -> None:
    """Save model + buffer under step-named files, then commit them by writing state.json."""
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    step = state["steps"]
    model_file, buffer_file = f"model_{step}.zip", f"replay_buffer_{step}.pkl"
    with atomic_path(ckpt_dir / model_file) as tmp:
        model.save(tmp)
    with atomic_path(ckpt_dir / buffer_file) as tmp:
        _save_buffer(model, tmp)
    write_json(ckpt_dir / STATE_FILE, {**state, "model_file": model_file, "buffer_file": buffer_file})
    for path in ckpt_dir.iterdir():  # files of older checkpoints and of interrupted writes
        if path.name not in (STATE_FILE, model_file, buffer_file):
            path.unlink()


def _write_curve(path: Path, rows: list[dict[str, float]]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CURVE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text(path, buffer.getvalue())


def train_expert(
    env_id: str,
    total_steps: int,
    out_dir: Path,
    *,
    sac: SACSettings,
    seed: int,
    eval_every: int,
    eval_episodes: int,
    checkpoint_every: int,
    progress: bool = True,
    torch_threads: int = 1,
    env_kwargs: dict | None = None,
) -> ExpertReport:
    """Train (or resume training) a SAC expert for `env_id` up to `total_steps` env steps.

    Resumes from out_dir/checkpoint when it was made for the same env id, seed and settings;
    otherwise warns and starts over. A resumed run continues the same training (weights,
    optimisers, alpha, replay buffer, step count) but is not bit-identical to an
    uninterrupted one: the training episode restarts at the checkpoint and the RNGs are
    reseeded with seed + resumed step. Same seed, settings and resume points -> same result.

    torch_threads: intra-op threads on CPU while training (restored afterwards).
    env_kwargs: passed to `make_env` for the training and evaluation envs (e.g. a shorter
    horizon in tests); part of the checkpoint's identity.
    """
    # Check everything cheap before any long compute.
    for name, value in (("total_steps", total_steps), ("eval_every", eval_every),
                        ("eval_episodes", eval_episodes), ("checkpoint_every", checkpoint_every),
                        ("torch_threads", torch_threads)):
        if int(value) <= 0:
            raise ValueError(f"{name} must be positive, got {value!r}")
    out_dir = Path(out_dir)
    ckpt_dir = out_dir / CHECKPOINT_DIR
    device = _training_device()
    env_kwargs = dict(env_kwargs or {})
    env = make_env(env_id, **env_kwargs)  # unknown env -> KeyError listing the known ones
    eval_env = make_env(env_id, **env_kwargs)
    identity = {"env_id": env_id, "seed": int(seed), "sac": sac.to_dict()}
    if env_kwargs:
        identity["env_kwargs"] = env_kwargs

    try:
        with _torch_threads(device, torch_threads):
            # Resume or start fresh.
            state = _read_checkpoint_state(ckpt_dir)
            if state is not None and {k: state.get(k) for k in identity} != identity:
                differs = [k for k in identity if state.get(k) != identity[k]]
                warnings.warn(
                    f"checkpoint {ckpt_dir} was made with another {', '.join(differs)} "
                    f"({ {k: state.get(k) for k in differs} } vs { {k: identity[k] for k in differs} }); "
                    "starting over.",
                    stacklevel=2,
                )
                state = None
            if state is not None and state["steps"] > total_steps:
                raise ValueError(
                    f"checkpoint {ckpt_dir} has {state['steps']} steps, more than total_steps={total_steps}; "
                    "raise total_steps or delete the checkpoint folder."
                )
            if state is None:
                model = _new_model(env, sac, seed, device)
                resumed_from, curve, earlier_seconds = 0, [], 0.0
            else:
                model = _load_checkpoint(ckpt_dir, state, env, device)
                resumed_from, curve = int(state["steps"]), list(state["curve"])
                # SB3's load does not restore the RNG streams; reseed from where we resume so
                # that a resumed run is itself reproducible.
                model.set_random_seed(int(seed) + resumed_from)
                earlier_seconds = float(state["train_seconds"])
                print(f"[experts] {env_id}: resuming from step {resumed_from} of {ckpt_dir}")

            # A logger without outputs: otherwise every `learn` call below would create an
            # empty /tmp/SB3-<date> folder. The learning curve is our log.
            model.set_logger(Logger(folder=None, output_formats=[]))
            start = time.perf_counter()
            policy = expert_policy(model, deterministic=True)

            def seconds_so_far() -> float:
                return earlier_seconds + time.perf_counter() - start

            def evaluate(step: int) -> np.ndarray:
                returns = _episode_returns(policy, eval_env, eval_episodes, seed + EVAL_SEED_OFFSET)
                curve.append({"step": step, "return_mean": float(returns.mean()),
                              "return_std": float(returns.std()), "wall_seconds": round(seconds_so_far(), 3)})
                _write_curve(out_dir / CURVE_FILE, curve)
                return returns

            def checkpoint(step: int) -> None:
                _write_checkpoint(ckpt_dir, model, {**identity, "steps": step, "curve": curve,
                                                    "train_seconds": seconds_so_far(),
                                                    "model_file": None, "buffer_file": None})

            steps = resumed_from
            last_eval = curve[-1]["step"] if curve else None
            with tqdm(total=total_steps, initial=steps, disable=not progress, unit="step",
                      desc=f"SAC {env_id}", dynamic_ncols=True) as bar:
                callback = _TqdmSteps(bar)
                while steps < total_steps:
                    # Learn up to the next evaluation or checkpoint boundary, whichever is first.
                    next_eval = (steps // eval_every + 1) * eval_every
                    next_ckpt = (steps // checkpoint_every + 1) * checkpoint_every
                    target = min(next_eval, next_ckpt, total_steps)
                    model.learn(target - steps, reset_num_timesteps=False, callback=callback,
                                progress_bar=False)
                    steps = model.num_timesteps
                    if steps % eval_every == 0 or steps == total_steps:
                        evaluate(steps)
                        last_eval = steps
                    if steps % checkpoint_every == 0 or steps == total_steps:
                        checkpoint(steps)

            # The final evaluation is the last curve row. When the checkpoint had already reached
            # total_steps (a rerun after a kill between checkpoint and expert.zip), that row is
            # in the saved curve; otherwise evaluate now.
            if last_eval != steps:
                evaluate(steps)
            with atomic_path(out_dir / MODEL_FILE) as tmp:
                model.save(tmp)
            final = curve[-1]
            return ExpertReport(env_id=env_id, steps=int(steps), return_mean=final["return_mean"],
                                return_std=final["return_std"], train_seconds=seconds_so_far(),
                                resumed_from_step=resumed_from)
    finally:
        env.close()
        eval_env.close()
