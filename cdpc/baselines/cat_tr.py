"""CAT-TR (You et al. 2022): PPO in the target with the true reward, guided by a frozen π_src.

CAT transfers a source policy through learned state-action correspondences. The target
policy is a Gaussian whose mean is

    μ(s) = H(π_src(G(s)))

with G: target state → source state (the *state encoder*, MLP 2×64 tanh), π_src the frozen
source SAC expert's deterministic actor (tanh-squashed mean, in source action units) and
H: source action → target action (the *action encoder*, MLP 2×64 tanh, squashed into the
target action box). PPO trains G, H, the state-independent log-std and a value network
(MLP 2×64 tanh on the target state); π_src's weights never change. It reads the true
target reward: a privileged baseline (the "-TR"), on the reward firewall's learning side
only because it is a *-TR baseline (DESIGN.md §4).

In SB3 terms (`CATPolicy`, an `ActorCriticPolicy`): the `mlp_extractor` returns as actor
latent the mapped action H(π_src(G(s))) and as critic latent the value MLP's features;
`action_net` is the identity, so the distribution's mean *is* the mapped action; the
optimiser holds only the trainable parameters (π_src's are frozen and left out of it).
Orthogonal initialisation (SB3's) is applied to G, H and the value MLP, never to π_src.

Normalisation. CAT has no target dataset, so G's input statistics (and the value
network's) come from a short seeded rollout of uniform random actions before training
(params `cat_tr.normalizer_steps` target steps, 0: none). They are fixed afterwards (not a
running normaliser) and **counted in the interaction budget**: `CATResult.interactions`
= PPO's timesteps + normalizer_steps. G's output statistics are those of `source_states`
when given (e.g. the source dataset's observations), else the identity. H's input is
scaled by π_src's action box (centre, half-range).

Budget. PPO collects whole rollouts of n_steps, so `settings.timesteps` is rounded *up* to
a multiple of n_steps (`ppo_timesteps`); `checkpoint_every` must itself be a multiple of
n_steps (params `cat_tr` refuses anything else: no silent change of a setting).

Layout of `out_dir`:
  ppo.zip                              the final SB3 PPO (`PPO.load(path)` works without cdpc's env)
  state_encoder.pt                     the final G as an `MLPMap` checkpoint ([..., d_tar] → [..., d_src])
  training_log.csv                     one row a PPO rollout: timesteps, return_mean (episodes
                                       finished in that rollout), episodes, window_return_mean
                                       (SB3's ep_info_buffer, last 100 episodes); no timings,
                                       so a rerun writes the same bytes
  checkpoints/state_encoder_XXXXXXX.pt G at timestep 0 and every checkpoint_every (and the last)
  checkpoints/resume/                  resume.json → ppo_<t>.zip + state_<t>.pkl (RNGs, env state, log)

Resume. A killed run continues from its last checkpoint and is **bit-identical** to an
uninterrupted run on MuJoCo (gymnasium) targets: the checkpoint holds PPO (weights,
optimiser, `_last_obs`, episode buffers), the global RNG states (python, numpy, torch) and
the env's state (MuJoCo integration state via `mj_getState`, the env's np_random, and the
TimeLimit/Monitor counters). For an env without a MuJoCo `model`/`data` (robosuite) the
env state cannot be captured: the resumed run resets the env at the checkpoint (a new
episode; seeded, so still reproducible, but not identical to an uninterrupted run) and
warns.
"""

from __future__ import annotations

import copy
import hashlib
import json
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.common.vec_env import DummyVecEnv
from torch import nn
from tqdm import tqdm

from cdpc.config import CATParams
from cdpc.envs import make_env
from cdpc.io import write_bytes_verified, write_json, write_text
from cdpc.models.normalizer import Normalizer
from cdpc.models.state_map import MLPMap
from cdpc.resume import CHECKPOINTS, checkpoint_file, checkpoint_steps
from cdpc.rollouts import Stateless
from cdpc.sb3_resume import load_ppo_checkpoint, read_ppo_checkpoint, sb3_zip_bytes, write_ppo_checkpoint
from cdpc.threads import torch_threads

PPO_FILE = "ppo.zip"
ENCODER_FILE = "state_encoder.pt"
LOG_FILE = "training_log.csv"
CHECKPOINT_DIR = CHECKPOINTS
RESUME_DIR = "resume"
RESUME_FILE = "resume.json"
LOG_COLUMNS = ("timesteps", "return_mean", "episodes", "window_return_mean")
# the random-action rollout for G's input statistics is reset with seeds away from PPO's
NORMALIZER_SEED_OFFSET = 2_000_029
# PPO's training episodes are reset from seed + this: SB3 would reset the first one with the
# seed itself, i.e. with an evaluation episode's initial state (`cdpc.evaluate.EVALUATION_SEED`
# + i); this keeps training away from the evaluation's and the validation's reset seeds.
TRAINING_RESET_SEED_OFFSET = 1_000_003

_ACTIVATIONS = {"ReLU": nn.ReLU, "Tanh": nn.Tanh, "ELU": nn.ELU, "LeakyReLU": nn.LeakyReLU, "GELU": nn.GELU,
                "SiLU": nn.SiLU}


# --------------------------------------------------------------------------------------
# Budget and result
# --------------------------------------------------------------------------------------


def ppo_timesteps(settings: CATParams) -> int:
    """The PPO timesteps actually run: `timesteps` rounded up to whole rollouts of n_steps."""
    return -(-int(settings.timesteps) // settings.n_steps) * settings.n_steps


@dataclass
class CATResult:
    """What `train_cat` produced. interactions = PPO timesteps + normaliser rollout steps."""

    model: PPO
    state_encoder: MLPMap
    interactions: int
    log: pd.DataFrame
    resumed_from: int


# --------------------------------------------------------------------------------------
# The networks
# --------------------------------------------------------------------------------------


class FrozenSourceActor(nn.Module):
    """π_src's deterministic actor: obs → low + (tanh(μ(obs)) + 1)/2 · (high − low), frozen.

    A copy of an SB3 SAC actor's `latent_pi` + `mu`, built from plain config (so the PPO zip
    stores only numbers, and its state_dict carries the weights).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: list[int], activation: str, low, high):
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(f"unsupported source actor activation {activation!r}; known: {', '.join(_ACTIVATIONS)}")
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        widths = [self.obs_dim, *[int(w) for w in hidden]]
        layers: list[nn.Module] = []
        for w_in, w_out in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(w_in, w_out), _ACTIVATIONS[activation]()]
        self.latent_pi = nn.Sequential(*layers)
        self.mu = nn.Linear(widths[-1], self.act_dim)
        self.register_buffer("low", torch.as_tensor(np.asarray(low, dtype=np.float32)).reshape(self.act_dim))
        self.register_buffer("high", torch.as_tensor(np.asarray(high, dtype=np.float32)).reshape(self.act_dim))
        self.requires_grad_(False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        squashed = torch.tanh(self.mu(self.latent_pi(obs)))
        return self.low + 0.5 * (squashed + 1.0) * (self.high - self.low)

    @staticmethod
    def config_of(sac) -> dict[str, Any]:
        """The config that rebuilds `sac`'s actor (raises for actors this copy cannot express)."""
        actor = sac.policy.actor
        if getattr(actor, "use_sde", False):
            raise ValueError("the source expert uses gSDE; CAT needs a plain SAC actor")
        if not isinstance(actor.features_extractor, FlattenExtractor):
            raise ValueError(f"the source expert's features extractor is {type(actor.features_extractor).__name__}, "
                             "expected FlattenExtractor (an MlpPolicy SAC)")
        hidden = [m.out_features for m in actor.latent_pi if isinstance(m, nn.Linear)]
        kinds = {type(m).__name__ for m in actor.latent_pi if not isinstance(m, nn.Linear)}
        if len(kinds) > 1 or (kinds and next(iter(kinds)) not in _ACTIVATIONS):
            raise ValueError(f"unsupported source actor layers {sorted(kinds)}")
        return {"obs_dim": int(np.prod(sac.observation_space.shape)), "act_dim": int(np.prod(sac.action_space.shape)),
                "hidden": hidden, "activation": next(iter(kinds)) if kinds else "ReLU",
                "low": [float(x) for x in sac.action_space.low], "high": [float(x) for x in sac.action_space.high]}

    @staticmethod
    def state_of(sac) -> dict[str, torch.Tensor]:
        actor = sac.policy.actor
        state = {f"latent_pi.{k}": v for k, v in actor.latent_pi.state_dict().items()}
        state.update({f"mu.{k}": v for k, v in actor.mu.state_dict().items()})
        state["low"] = torch.as_tensor(sac.action_space.low, dtype=torch.float32)
        state["high"] = torch.as_tensor(sac.action_space.high, dtype=torch.float32)
        return {k: v.detach().cpu().clone() for k, v in state.items()}


class _Critic(nn.Module):
    """Value features: normalised target state → MLP (tanh); SB3's value_net maps them to V."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], normalizer: Normalizer):
        super().__init__()
        self.normalizer = normalizer
        widths = [in_dim, *hidden]
        layers: list[nn.Module] = []
        for w_in, w_out in zip(widths[:-1], widths[1:]):
            layers += [nn.Linear(w_in, w_out), nn.Tanh()]
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalizer.normalize(obs))


class CATExtractor(nn.Module):
    """SB3's mlp_extractor for CAT: actor latent = H(π_src(G(s))) (the mean action), critic latent = MLP(s)."""

    def __init__(self, state_encoder: MLPMap, source_actor: FrozenSourceActor, action_encoder: MLPMap,
                 critic: _Critic):
        super().__init__()
        self.state_encoder, self.source_actor, self.action_encoder, self.critic = (
            state_encoder, source_actor, action_encoder, critic)
        self.latent_dim_pi = action_encoder.out_dim
        self.latent_dim_vf = critic.net[-2].out_features

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        return self.action_encoder(self.source_actor(self.state_encoder(features)))

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        return self.critic(features)

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)


def _stats(normalizer_stats: dict | None, dim: int) -> Normalizer:
    if normalizer_stats is None:
        return Normalizer(dim)
    return Normalizer(dim, mean=normalizer_stats["mean"], std=normalizer_stats["std"])


class CATPolicy(ActorCriticPolicy):
    """SB3 actor-critic whose Gaussian mean is H(π_src(G(s))); trains G, H, log-std and the critic.

    Extra constructor arguments (all plain numbers, so SB3 saves them in the zip's JSON):
    source_actor (FrozenSourceActor config), encoder_hidden, value_hidden, target_stats /
    source_stats ({"mean": [...], "std": [...]} or None: G's in / out statistics).
    The frozen actor's weights are copied in by `train_cat` (and restored by PPO.load).
    """

    def __init__(self, observation_space, action_space, lr_schedule, *, source_actor: dict,
                 encoder_hidden=(64, 64), value_hidden=(64, 64), target_stats: dict | None = None,
                 source_stats: dict | None = None, **kwargs):
        self.source_actor_config = dict(source_actor)
        self.encoder_hidden, self.value_hidden = tuple(encoder_hidden), tuple(value_hidden)
        self.target_stats, self.source_stats = target_stats, source_stats
        kwargs.setdefault("activation_fn", nn.Tanh)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(source_actor=self.source_actor_config, encoder_hidden=self.encoder_hidden,
                    value_hidden=self.value_hidden, target_stats=self.target_stats, source_stats=self.source_stats)
        return data

    def _build_mlp_extractor(self) -> None:
        d_tar = int(np.prod(self.observation_space.shape))
        a_tar = int(np.prod(self.action_space.shape))
        actor = FrozenSourceActor(**self.source_actor_config)
        state_encoder = MLPMap(d_tar, actor.obs_dim, self.encoder_hidden, activation="tanh",
                               in_normalizer=_stats(self.target_stats, d_tar),
                               out_normalizer=_stats(self.source_stats, actor.obs_dim))
        src_low, src_high = actor.low.numpy().astype(np.float64), actor.high.numpy().astype(np.float64)
        action_encoder = MLPMap(actor.act_dim, a_tar, self.encoder_hidden, activation="tanh",
                                low=self.action_space.low, high=self.action_space.high,
                                in_normalizer=Normalizer(actor.act_dim, mean=(src_low + src_high) / 2,
                                                         std=(src_high - src_low) / 2))
        critic = _Critic(d_tar, self.value_hidden, _stats(self.target_stats, d_tar))
        self.mlp_extractor = CATExtractor(state_encoder, actor, action_encoder, critic)

    def _build(self, lr_schedule) -> None:
        if self.use_sde:
            raise ValueError("CATPolicy does not support gSDE")
        self._build_mlp_extractor()
        extractor = self.mlp_extractor
        self.action_net = nn.Identity()  # the latent is the mean action
        self.log_std = nn.Parameter(torch.ones(extractor.latent_dim_pi) * self.log_std_init, requires_grad=True)
        self.value_net = nn.Linear(extractor.latent_dim_vf, 1)
        if self.ortho_init:  # SB3's gains; never on the frozen π_src
            for module, gain in ((extractor.state_encoder, np.sqrt(2)), (extractor.action_encoder, np.sqrt(2)),
                                 (extractor.critic, np.sqrt(2)), (self.value_net, 1.0)):
                module.apply(partial(self.init_weights, gain=gain))
        trainable = [p for p in self.parameters() if p.requires_grad]
        self.optimizer = self.optimizer_class(trainable, lr=lr_schedule(1), **self.optimizer_kwargs)

    # handy accessors
    @property
    def state_encoder(self) -> MLPMap:
        return self.mlp_extractor.state_encoder

    @property
    def action_encoder(self) -> MLPMap:
        return self.mlp_extractor.action_encoder

    @property
    def source_actor(self) -> FrozenSourceActor:
        return self.mlp_extractor.source_actor

    def mean_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """The Gaussian's mean for a batch of target observations (= H(π_src(G(obs))))."""
        return self.get_distribution(obs).distribution.mean


def cat_policy(model: PPO) -> Stateless:
    """Deterministic target policy obs (one or a batch) → action, for `cdpc.evaluate.episode_returns`."""
    return Stateless(lambda observations: model.predict(np.asarray(observations, dtype=np.float32),
                                                        deterministic=True)[0])


def state_encoder_of(model: PPO) -> MLPMap:
    """A detached copy of G (eval mode, CPU): a state decoder [..., d_tar] → [..., d_src]."""
    return copy.deepcopy(model.policy.state_encoder).cpu().eval()


# --------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------


def checkpoint_path(out_dir: str | Path, timesteps: int) -> Path:
    return checkpoint_file(out_dir, "state_encoder", timesteps, digits=7)


def checkpoint_iterations(out_dir: str | Path) -> list[int]:
    """The timesteps at which G checkpoints exist in out_dir, ascending."""
    return checkpoint_steps(out_dir, "state_encoder")


def _write_log(path: Path, rows: list[dict]) -> pd.DataFrame:
    frame = pd.DataFrame(rows, columns=list(LOG_COLUMNS))
    write_text(path, frame.to_csv(index=False))
    return frame


# --------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------


class _Progress(BaseCallback):
    """A tqdm bar by env step, and one log row per rollout (episodes finished in it)."""

    def __init__(self, bar, rows: list[dict]):
        super().__init__()
        self.bar, self.rows = bar, rows
        self.returns: list[float] = []

    def _on_rollout_start(self) -> None:
        self.returns = []

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        for info in self.locals.get("infos", ()):
            if "episode" in info:
                self.returns.append(float(info["episode"]["r"]))
        return True

    def _on_rollout_end(self) -> None:
        window = [float(ep["r"]) for ep in self.model.ep_info_buffer]
        self.rows.append({"timesteps": int(self.model.num_timesteps),
                          "return_mean": float(np.mean(self.returns)) if self.returns else float("nan"),
                          "episodes": len(self.returns),
                          "window_return_mean": float(np.mean(window)) if window else float("nan")})


def _normalizer_stats(target_id: str, steps: int, seed: int, env_kwargs: dict) -> dict | None:
    """Mean/std of target observations under uniform random actions (seeded); None for steps=0."""
    if steps == 0:
        return None
    env = make_env(target_id, **env_kwargs)
    try:
        rng = np.random.default_rng([int(seed), NORMALIZER_SEED_OFFSET])
        low, high = env.action_space.low, env.action_space.high
        obs, _ = env.reset(seed=int(seed) + NORMALIZER_SEED_OFFSET)
        observations, episode = [np.asarray(obs, dtype=np.float64)], 0
        for _ in range(steps):
            obs, _, terminated, truncated, _ = env.step(rng.uniform(low, high).astype(env.action_space.dtype))
            if terminated or truncated:
                episode += 1
                obs, _ = env.reset(seed=int(seed) + NORMALIZER_SEED_OFFSET + episode)
            observations.append(np.asarray(obs, dtype=np.float64))
    finally:
        env.close()
    normalizer = Normalizer.from_data(np.stack(observations))
    return {"mean": normalizer.mean.tolist(), "std": normalizer.std.tolist()}


def training_reset_seed(seed: int) -> int:
    """The reset seed of PPO's first training episode (the later ones follow from its generator)."""
    return int(seed) + TRAINING_RESET_SEED_OFFSET


def _tensors_sha256(tensors: dict[str, torch.Tensor]) -> str:
    digest = hashlib.sha256()
    for key in sorted(tensors):
        digest.update(key.encode())
        digest.update(tensors[key].numpy().tobytes())
    return digest.hexdigest()


def _restart_hint(out_dir: Path) -> str:
    return f"Delete {out_dir / CHECKPOINT_DIR} to start CAT-TR over."


def _make_venv(target_id: str, env_kwargs: dict) -> DummyVecEnv:
    return DummyVecEnv([lambda: Monitor(make_env(target_id, **env_kwargs))])


def train_cat(target_id: str, source_expert_path: str | Path, settings: CATParams, *, seed: int,
              out_dir: str | Path, max_episode_steps: int = 0, progress: bool = True,
              source_states: np.ndarray | None = None, device: str = "cpu", threads: int = 1) -> CATResult:
    """Train CAT-TR in `target_id` guided by the SAC expert at `source_expert_path`; resumable.

    settings: params `cat_tr` (CAT's PPO settings: the TJU transfer repo's n_steps 2048, 10
    epochs, lr 3e-4, clip 0.2; SB3's defaults otherwise: batch 64, gamma 0.99, lambda 0.95).

    seed: PPO's seed (networks, action noise, minibatches) and the normaliser rollout's; the
    training episodes are reset from `training_reset_seed(seed)`, away from the evaluation's.
    max_episode_steps > 0 caps target episodes (smoke scale). source_states: source
    observations [..., d_src] for G's output statistics (optional). device: "cpu"
    by default (PPO with small MLPs is faster there); threads: torch intra-op threads.
    A rerun on a finished out_dir returns the finished result without training.
    """
    from cdpc.experts import load_expert

    if not isinstance(settings, CATParams):
        raise TypeError(f"settings must be the params section cat_tr (CATParams), got {type(settings).__name__}")
    if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) \
            or max_episode_steps < 0:
        raise ValueError(f"max_episode_steps must be an integer >= 0, got {max_episode_steps!r}")
    out_dir = Path(out_dir)
    env_kwargs = {"max_episode_steps": int(max_episode_steps)} if max_episode_steps else {}
    sac = load_expert(source_expert_path, device="cpu")
    actor_config = FrozenSourceActor.config_of(sac)
    actor_state = FrozenSourceActor.state_of(sac)
    probe = make_env(target_id, **env_kwargs)
    obs_space, act_space = probe.observation_space, probe.action_space
    probe.close()
    if not isinstance(act_space, gym.spaces.Box) or not isinstance(obs_space, gym.spaces.Box):
        raise ValueError(f"{target_id}: CAT needs Box observation and action spaces, got {obs_space} and {act_space}")
    source_stats = None
    if source_states is not None:
        source_states = np.asarray(source_states, dtype=np.float64)
        if source_states.ndim < 1 or source_states.shape[-1] != actor_config["obs_dim"]:
            raise ValueError(f"source_states must have shape [..., {actor_config['obs_dim']}] (the source expert's "
                             f"observation size), got {source_states.shape}")
        normalizer = Normalizer.from_data(source_states)
        source_stats = {"mean": normalizer.mean.tolist(), "std": normalizer.std.tolist()}

    # what a checkpoint must share with this call to be continued (timesteps may grow: a run can be extended)
    identity = {"target_id": target_id, "seed": int(seed), "training_reset_seed": training_reset_seed(seed),
                "settings": {k: v for k, v in asdict(settings).items() if k != "timesteps"},
                "max_episode_steps": int(max_episode_steps), "source_actor": actor_config,
                "source_actor_sha256": _tensors_sha256(actor_state),
                "source_stats": source_stats}
    resume_dir = out_dir / CHECKPOINT_DIR / RESUME_DIR
    state = read_ppo_checkpoint(resume_dir, RESUME_FILE, _restart_hint(out_dir))
    total = ppo_timesteps(settings)
    if state is not None:
        differs = [k for k in identity if json.loads(json.dumps(identity[k])) != state["identity"].get(k)]
        if differs:
            raise ValueError(f"the checkpoint in {resume_dir} was made with another {', '.join(differs)}; "
                             f"delete {out_dir / CHECKPOINT_DIR} to start over (nothing was overwritten)")
        if state["timesteps"] > total:
            raise ValueError(f"the checkpoint in {resume_dir} has {state['timesteps']} timesteps, more than "
                             f"settings.timesteps={settings.timesteps}; raise it or delete the checkpoints")

    venv = _make_venv(target_id, env_kwargs)
    try:
        with torch_threads(threads) if device == "cpu" else nullcontext():
            if state is None:
                target_stats = _normalizer_stats(target_id, settings.normalizer_steps, seed, env_kwargs)
                model = PPO(
                    CATPolicy, venv, learning_rate=settings.learning_rate, n_steps=settings.n_steps,
                    batch_size=settings.batch_size, n_epochs=settings.n_epochs, gamma=settings.gamma,
                    gae_lambda=settings.gae_lambda, clip_range=settings.clip_range, seed=int(seed), device=device,
                    verbose=0,
                    policy_kwargs={"source_actor": actor_config, "encoder_hidden": list(settings.encoder_hidden),
                                   "value_hidden": list(settings.value_hidden), "target_stats": target_stats,
                                   "source_stats": source_stats, "log_std_init": float(settings.log_std_init)})
                model.policy.source_actor.load_state_dict(actor_state)
                venv.seed(training_reset_seed(seed))  # replaces the reset PPO queued with `seed`
                resumed_from, rows = 0, []
            else:
                model = load_ppo_checkpoint(resume_dir, RESUME_FILE, state, venv, device,
                                            int(state["identity"]["training_reset_seed"]), _restart_hint(out_dir))
                resumed_from, rows = int(state["timesteps"]), state["extra"]["rows"]
                if progress:
                    print(f"[cat_tr] {target_id}: resuming from timestep {resumed_from} of {resume_dir}")
            model.set_logger(Logger(folder=None, output_formats=[]))

            def checkpoint(steps: int) -> None:
                state_encoder_of(model).save(checkpoint_path(out_dir, steps))
                write_ppo_checkpoint(resume_dir, model, venv, RESUME_FILE, steps, identity,
                                     {"rows": json.loads(json.dumps(rows))})
                _write_log(out_dir / LOG_FILE, rows)

            if state is None:
                checkpoint(0)
            steps = int(model.num_timesteps)
            with tqdm(total=total, initial=steps, disable=not progress, unit="step", desc=f"CAT {target_id}",
                      dynamic_ncols=True) as bar:
                callback = _Progress(bar, rows)
                while steps < total:
                    target = min((steps // settings.checkpoint_every + 1) * settings.checkpoint_every, total)
                    model.learn(target - steps, reset_num_timesteps=False, callback=callback, progress_bar=False)
                    steps = int(model.num_timesteps)
                    if steps % settings.checkpoint_every == 0 or steps >= total:
                        checkpoint(steps)
            write_bytes_verified(out_dir / PPO_FILE, sb3_zip_bytes(model))
            encoder = state_encoder_of(model)
            encoder.save(out_dir / ENCODER_FILE)
            log = _write_log(out_dir / LOG_FILE, rows)
            # no paths: the folder must not depend on where the project lives (the identity names the actor by its hash)
            write_json(out_dir / "cat_tr.json", {**identity, "ppo_timesteps": steps,
                                                 "interactions": steps + settings.normalizer_steps})
            return CATResult(model=model, state_encoder=encoder, interactions=steps + settings.normalizer_steps,
                             log=log, resumed_from=resumed_from)
    finally:
        venv.close()
