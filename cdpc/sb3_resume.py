"""Stable-baselines3 models saved byte-stably and resumed exactly: SAC (the experts) and PPO (CAT-TR).

The torch loops of the study resume through `cdpc.resume`; SB3's own `learn` loops need more:

- **Byte-stable zips** (`sb3_zip_bytes`): SB3's save holds wall-clock times, zip dates and
  memory addresses. Left out or zeroed, a rerun or a resumed run gives the same bytes (the
  same DVC hash), so nothing downstream reruns.
- **A checkpoint folder** (`write_checkpoint`, `read_manifest`): the files of a checkpoint
  carry its step in their names and a content hash beside them; a JSON manifest written last
  (atomically) says which files belong together, so a kill at any point leaves the previous
  checkpoint whole. The next checkpoint removes the orphans.
- **SAC** (`write_sac_checkpoint`, `load_sac_checkpoint`): model + replay buffer, the buffer
  saved with its filled rows only. The training episode restarts at every checkpoint
  boundary (`cdpc.experts`), so no env state is needed.
- **PPO** (`write_ppo_checkpoint`, `load_ppo_checkpoint`): model + the global RNGs + the env's
  state (MuJoCo physics, the env's generator, every wrapper's counters), so the resumed
  rollout continues mid-episode exactly where the killed one was.
"""

from __future__ import annotations

import copy
import io
import json
import pickle
import random
import re
import sys
import warnings
import zipfile
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv

from cdpc.io import DIGEST_SUFFIX, CorruptFileError, read_bytes_verified, verify_file, write_bytes_verified, write_json

# --------------------------------------------------------------------------- byte-stable zips

_ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)  # zip's earliest date, for every member
# SB3 writes a readable repr of every class attribute beside its pickle (the policy's and the
# buffer's methods: "<function SACPolicy.forward at 0x7f...>"); the address differs in every
# process. Loading reads the pickle alone, so the address is dropped.
_ADDRESS = re.compile(rb" at 0x[0-9a-fA-F]+")


def sb3_zip_bytes(model: BaseAlgorithm, exclude: tuple[str, ...] = ()) -> bytes:
    """SB3's zip of `model` (SAC, PPO), byte-deterministic for the same training.

    Left out or zeroed: the start time of `learn`, the seconds in each episode's record
    (Monitor's "t"), the members' dates and the memory addresses in the readable part of
    "data", so a rerun, in this process or another, or a resumed run gives the same bytes
    (and the same DVC hash). `exclude`: more attributes not to save.
    """
    # The episode records as fresh dicts, times zeroed: the pickle of a record depends on which
    # of its key objects are shared with other records, and a resumed run's are read from a file.
    records = getattr(model, "ep_info_buffer", None)
    if records is not None:
        model.ep_info_buffer = deque(({sys.intern(str(key)): 0.0 if key == "t" else value for key, value in info.items()}
                                      for info in records), maxlen=records.maxlen)
    written = io.BytesIO()
    try:
        model.save(written, exclude=["start_time", *exclude])
    finally:
        if records is not None:
            model.ep_info_buffer = records
    return normalised_zip(written.getvalue())


def normalised_zip(data: bytes) -> bytes:
    """An SB3 zip with every member dated _ZIP_EPOCH and no memory address in "data" (idempotent)."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as source, zipfile.ZipFile(out, "w") as target:
        for info in source.infolist():
            member = zipfile.ZipInfo(info.filename, date_time=_ZIP_EPOCH)
            member.compress_type, member.external_attr = info.compress_type, info.external_attr
            content = source.read(info)
            target.writestr(member, _ADDRESS.sub(b"", content) if info.filename == "data" else content)
    return out.getvalue()


# --------------------------------------------------------------------------- the checkpoint folder


def write_checkpoint(folder: Path, files: dict[str, bytes], manifest_file: str, manifest: dict) -> None:
    """Write `files` (each with its content hash), then the manifest naming them; remove the rest."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        write_bytes_verified(folder / name, data)
    write_json(folder / manifest_file, manifest)
    keep = {manifest_file, *files, *(f"{name}{DIGEST_SUFFIX}" for name in files)}
    for path in folder.iterdir():  # files of older checkpoints and of interrupted writes
        if path.is_file() and path.name not in keep:
            path.unlink()


def read_manifest(folder: Path, manifest_file: str, keys: tuple[str, ...], hint: str) -> dict[str, Any] | None:
    """A checkpoint's manifest, None if there is none; a clear error (ending in `hint`) if unreadable."""
    path = folder / manifest_file
    if not path.exists():
        return None
    try:
        manifest = json.loads(path.read_text())
        for key in keys:
            manifest[key]
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as err:
        raise RuntimeError(f"corrupt checkpoint state {path}: {err!r}. {hint}") from err
    return manifest


def _verified(folder: Path, manifest_file: str, name: str, hint: str, read: bool = False) -> Path | bytes:
    """The path of a checkpoint file named in the manifest (or, read=True, its bytes), hash-checked."""
    path = folder / name
    if not path.is_file():
        raise RuntimeError(f"checkpoint file {path} named in {folder / manifest_file} is missing. {hint}")
    try:
        if read:
            return read_bytes_verified(path)
        verify_file(path)
        return path
    except CorruptFileError as err:
        raise RuntimeError(f"{err}. {hint}") from err


# --------------------------------------------------------------------------- SAC: model + replay buffer

# The per-transition arrays of SB3's ReplayBuffer (all of shape (buffer_size, n_envs, ...)).
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _buffer_bytes(model: SAC) -> bytes:
    """The replay buffer pickled (as SB3's save_replay_buffer does) with only its filled rows.

    SB3 pickles all buffer_size rows, filled or not: 232 MB for a 1e6 buffer on Reacher
    after 5000 steps. Until the buffer is full, rows from `pos` on are zeros, so we cut them
    off for the save and `_grow_buffer` restores them after loading.
    """
    buffer = model.replay_buffer
    if buffer.full:
        return pickle.dumps(buffer, protocol=pickle.HIGHEST_PROTOCOL)
    full_arrays = {name: getattr(buffer, name) for name in _BUFFER_ARRAYS if hasattr(buffer, name)}
    try:
        for name, array in full_arrays.items():
            setattr(buffer, name, array[: buffer.pos])
        return pickle.dumps(buffer, protocol=pickle.HIGHEST_PROTOCOL)
    finally:
        for name, array in full_arrays.items():
            setattr(buffer, name, array)


def _grow_buffer(buffer) -> None:
    """Pad a buffer saved by `_buffer_bytes` back to buffer_size rows of zeros."""
    for name in _BUFFER_ARRAYS:
        array = getattr(buffer, name, None)
        if array is not None and len(array) < buffer.buffer_size:
            grown = np.zeros((buffer.buffer_size, *array.shape[1:]), dtype=array.dtype)
            grown[: len(array)] = array
            setattr(buffer, name, grown)


def write_sac_checkpoint(folder: Path, model: SAC, manifest_file: str, state: dict[str, Any],
                         exclude: tuple[str, ...]) -> None:
    """model_<step>.zip (without `exclude`) and replay_buffer_<step>.pkl, then the manifest: `state`
    (which holds "steps") with the two file names."""
    step = state["steps"]
    model_file, buffer_file = f"model_{step}.zip", f"replay_buffer_{step}.pkl"
    write_checkpoint(folder, {model_file: sb3_zip_bytes(model, exclude), buffer_file: _buffer_bytes(model)},
                     manifest_file, {**state, "model_file": model_file, "buffer_file": buffer_file})


def load_sac_checkpoint(folder: Path, manifest_file: str, state: dict[str, Any], env, device: str,
                        hint: str) -> SAC:
    """The SAC model and replay buffer a manifest names, both hash-checked."""
    model_path = _verified(folder, manifest_file, state["model_file"], hint)
    buffer_path = _verified(folder, manifest_file, state["buffer_file"], hint)
    try:
        model = SAC.load(model_path, env=env, device=device)
    except Exception as err:
        raise RuntimeError(f"corrupt checkpoint model {model_path}: {err!r}. {hint}") from err
    try:
        model.load_replay_buffer(buffer_path)
        _grow_buffer(model.replay_buffer)
    except Exception as err:
        raise RuntimeError(f"corrupt checkpoint replay buffer {buffer_path}: {err!r}. {hint}") from err
    return model


# --------------------------------------------------------------------------- PPO: model + RNGs + env state

# a wrapper's state is all its attributes (TimeLimit's step count, Monitor's episode sums, the env
# checker's flags and last data...) but these: the env itself, Monitor's writer, and Monitor's
# wall-clock times (they only time the episodes, and would make every checkpoint's bytes differ)
_WRAPPER_SKIP = ("env", "results_writer", "t_start", "episode_times")


def _env_chain(env) -> list:
    """[outermost wrapper, ..., the unwrapped env]."""
    chain = [env]
    while isinstance(chain[-1], gym.Wrapper):
        chain.append(chain[-1].env)
    return chain


def _env_state(venv: DummyVecEnv) -> list[dict] | None:
    """Everything that decides the env's next steps, or None where it cannot be captured."""
    import mujoco

    states = []
    for env in venv.envs:
        chain = _env_chain(env)
        base = chain[-1]
        if not (isinstance(getattr(base, "model", None), mujoco.MjModel)
                and isinstance(getattr(base, "data", None), mujoco.MjData)):
            return None
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        physics = np.empty(mujoco.mj_stateSize(base.model, spec), dtype=np.float64)
        mujoco.mj_getState(base.model, base.data, physics, spec)
        wrappers = [{name: copy.deepcopy(value) for name, value in vars(w).items() if name not in _WRAPPER_SKIP}
                    for w in chain[:-1]]
        states.append({"physics": physics, "np_random": copy.deepcopy(base.np_random.bit_generator.state),
                       "np_random_seed": getattr(base, "_np_random_seed", None), "wrappers": wrappers})
    return states


def _set_env_state(venv: DummyVecEnv, states: list[dict]) -> None:
    import mujoco

    for env, state in zip(venv.envs, states):
        chain = _env_chain(env)
        base = chain[-1]
        mujoco.mj_setState(base.model, base.data, state["physics"], mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_kinematics(base.model, base.data)  # body positions of the restored state
        base.np_random.bit_generator.state = state["np_random"]
        if state["np_random_seed"] is not None:
            base._np_random_seed = state["np_random_seed"]
        for wrapper, attrs in zip(chain[:-1], state["wrappers"]):
            for name, value in attrs.items():
                setattr(wrapper, name, copy.deepcopy(value))


def _rng_state() -> dict:
    # torch's state as plain bytes: a pickled tensor carries a per-process storage key
    return {"python": random.getstate(), "numpy": np.random.get_state(),
            "torch": torch.get_rng_state().numpy().tobytes()}


def _set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(torch.frombuffer(bytearray(state["torch"]), dtype=torch.uint8))


PPO_KEYS = ("timesteps", "ppo_file", "state_file", "identity")


def write_ppo_checkpoint(folder: Path, model: PPO, venv: DummyVecEnv, manifest_file: str, steps: int,
                         identity: dict, extra: dict) -> None:
    """ppo_<steps>.zip and state_<steps>.pkl (the RNGs, the env's state and `extra`), then the manifest."""
    ppo_file, state_file = f"ppo_{steps:07d}.zip", f"state_{steps:07d}.pkl"
    payload = {**extra, "rng": _rng_state(), "env": _env_state(venv)}
    write_checkpoint(folder, {ppo_file: sb3_zip_bytes(model), state_file: pickle.dumps(payload)}, manifest_file,
                     {"timesteps": int(steps), "ppo_file": ppo_file, "state_file": state_file, "identity": identity})


def read_ppo_checkpoint(folder: Path, manifest_file: str, hint: str) -> dict | None:
    """The manifest with the state pickle read in as "extra" (hash-checked), None if there is none."""
    manifest = read_manifest(folder, manifest_file, PPO_KEYS, hint)
    if manifest is None:
        return None
    state_bytes = _verified(folder, manifest_file, manifest["state_file"], hint, read=True)
    try:
        manifest["extra"] = pickle.loads(state_bytes)
    except (pickle.UnpicklingError, EOFError, TypeError) as err:
        raise RuntimeError(f"corrupt checkpoint state {folder / manifest['state_file']}: {err!r}. {hint}") from err
    return manifest


def load_ppo_checkpoint(folder: Path, manifest_file: str, state: dict, venv: DummyVecEnv, device: str,
                        first_reset_seed: int, hint: str) -> PPO:
    """The PPO model of a checkpoint on `venv`, with the RNGs and the env's state put back."""
    path = _verified(folder, manifest_file, state["ppo_file"], hint)
    try:
        model = PPO.load(path, env=venv, device=device, force_reset=False)
    except Exception as err:
        raise RuntimeError(f"corrupt checkpoint model {path}: {err!r}. {hint}") from err
    extra = state["extra"]
    if model._last_obs is None:  # a checkpoint before the first rollout: PPO.load queued a reset with `seed`
        venv.seed(first_reset_seed)
    elif extra["env"] is None:
        warnings.warn(f"the env of {folder} has no capturable state: the resumed run starts a new episode "
                      "(reproducible, but not identical to an uninterrupted run)", stacklevel=3)
        model._last_obs = None
        venv.seed(first_reset_seed + int(state["timesteps"]))
    else:
        venv._reset_seeds()  # PPO.load queued a seeded reset; the episode continues instead
        _set_env_state(venv, extra["env"])
    _set_rng_state(extra["rng"])
    return model
