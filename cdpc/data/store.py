"""Store episodes as a Minari dataset in a project folder, atomically, with checked metadata.

Layout of a dataset at `path` (a folder; the same layout Minari uses under its root):

    path/
      data/metadata.json     Minari's metadata (spaces, env spec, counts; cdpc's record under "cdpc")
      data/main_data.hdf5    Minari's episodes: observations, actions, rewards, terminations,
                             truncations; per-episode attributes "seed" and "behaviour"
      cdpc.json              cdpc's record + SHA-256 of the two files above; written last

Other offline-RL tools read it with Minari's own loader: `minari.MinariDataset(path / "data")`,
or `minari.load_dataset(path.name)` with `MINARI_DATASETS_PATH=path.parent`.

**Where Minari writes.** Minari creates datasets under `$MINARI_DATASETS_PATH` (default
`~/.minari/datasets`). `write_dataset` points that variable, for the duration of the call,
at a fresh temporary folder beside `path`, lets Minari build the dataset there, writes
cdpc.json, then renames the folder to `path`. Nothing is written to the home folder.

**Atomicity.** A reader sees the old dataset, the new one, or (for an instant while an old
one is replaced) none, never a partial one: the rename is the commit, and a dataset without
a cdpc.json whose hashes match is refused as corrupt.

**Metadata check.** cdpc.json records the caller's metadata (params, seeds) plus env id,
counts and package versions. `check_metadata(path, expected)` compares every expected key
(nested dicts by dotted path) and raises `DatasetMismatchError` naming the file and keys.

Reading rewards is not this module's business: the learner's reward-free view and the one
accessor of true rewards live in `cdpc.data.firewall`, the source view in `cdpc.data.source`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from cdpc.data.collect import Episode, collect_episodes, collection_params

FORMAT = "cdpc-minari-dataset/1"
SIDECAR = "cdpc.json"
DATA_FILES = ("data/main_data.hdf5", "data/metadata.json")
# Keys write_dataset adds to the record; callers' metadata may not redefine them.
RESERVED_KEYS = ("env_id", "versions", "n_episodes", "n_transitions", "n_expert_episodes",
                 "n_expert_transitions", "reset_seeds")


class DatasetError(Exception):
    """Base of the dataset errors below."""


class DatasetCorruptError(DatasetError):
    """A dataset folder is missing, truncated, incomplete or altered."""


class DatasetMismatchError(DatasetError):
    """A dataset was made with other params than the caller expects."""


# --------------------------------------------------------------------------- writing


def write_dataset(path: str | os.PathLike, episodes: Sequence[Episode], *, env_id: str,
                  metadata: dict) -> Path:
    """Write `episodes` (of env `env_id`) as a Minari dataset at `path`, atomically.

    metadata: the params and seeds that made the data (JSON-serialisable); stored with
    env id, counts and package versions, and checked on load. An existing dataset at `path`
    is replaced; any other existing file or non-empty folder there is left alone (error).
    """
    from cdpc.envs import ENV_IDS

    path = Path(path)
    env_id = ENV_IDS.get(env_id, env_id)  # a key like "Reacher-3joints-v0" -> its full id
    episodes = list(episodes)
    if not episodes:
        raise ValueError("write_dataset needs at least one episode")
    _check_same_shapes(episodes)
    record = _make_record(episodes, env_id=env_id, metadata=metadata)
    if path.exists() and not (path / SIDECAR).is_file():
        if path.is_file() or any(path.iterdir()):
            raise FileExistsError(f"{path} exists and is not a cdpc dataset; refusing to overwrite it")

    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{path.name}.writing-*"):  # left by a killed write
        shutil.rmtree(stale, ignore_errors=True)
    staging_root = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.writing-"))
    try:
        staged = staging_root / _dataset_id(path)
        _write_with_minari(staged, episodes, env_id=env_id, record=record)
        record["files"] = {name: _sha256(staged / name) for name in DATA_FILES}
        (staged / SIDECAR).write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
        _replace_folder(staged, path)
    finally:
        shutil.rmtree(staging_root, ignore_errors=True)
    return path


def collect_dataset(path: str | os.PathLike, env_id: str, policy, *, domain: str, transitions: int,
                    expert_ratio: float, seed: int, max_episode_steps: int = 0) -> tuple[list[Episode], dict]:
    """Collect a stage's dataset with `policy` (`collect_episodes`) and write it at `path`.

    domain: "source" or "target", recorded with the collection params in the metadata.
    Returns the episodes and that metadata (what a reader checks the dataset against).
    """
    episodes = collect_episodes(env_id, policy, transitions=transitions, expert_ratio=expert_ratio, seed=seed,
                                max_episode_steps=max_episode_steps)
    metadata = {"domain": domain,
                "params": collection_params(transitions, expert_ratio, seed, max_episode_steps)}
    write_dataset(path, episodes, env_id=env_id, metadata=metadata)
    return episodes, metadata


def _check_same_shapes(episodes: Sequence[Episode]) -> None:
    first = episodes[0]
    for i, ep in enumerate(episodes):
        if ep.observations.shape[1:] != first.observations.shape[1:] or ep.actions.shape[1:] != first.actions.shape[1:]:
            raise ValueError(f"episode {i} has observation/action shapes {ep.observations.shape[1:]}/"
                             f"{ep.actions.shape[1:]}, episode 0 has {first.observations.shape[1:]}/{first.actions.shape[1:]}")


def _make_record(episodes: Sequence[Episode], *, env_id: str, metadata: dict) -> dict:
    """The cdpc record: the caller's metadata + what write_dataset knows itself."""
    try:
        user = json.loads(json.dumps(metadata, default=_json_default))
    except (TypeError, ValueError) as error:
        raise TypeError(f"dataset metadata must be JSON-serialisable: {error}") from None
    clashes = sorted(set(user) & set(RESERVED_KEYS))
    if clashes:
        raise ValueError(f"dataset metadata may not set {', '.join(clashes)}: write_dataset records them itself")
    expert = [e for e in episodes if e.behaviour == "expert"]
    return {
        "format": FORMAT,
        **user,
        "env_id": env_id,
        "n_episodes": len(episodes),
        "n_transitions": int(sum(e.length for e in episodes)),
        "n_expert_episodes": len(expert),
        "n_expert_transitions": int(sum(e.length for e in expert)),
        "reset_seeds": _seed_summary([e.seed for e in episodes]),
        "versions": package_versions(),
    }


def _seed_summary(seeds: list[int]) -> dict | list[int]:
    """Seeds compactly: {"first", "count"} when consecutive (the usual case), else the list."""
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return {"first": seeds[0], "count": len(seeds)}
    return seeds


def package_versions() -> dict[str, str]:
    """Versions of the packages that shape the data."""
    import gymnasium
    import minari
    import mujoco

    import cdpc

    return {"cdpc": cdpc.__version__, "minari": minari.__version__, "gymnasium": gymnasium.__version__,
            "mujoco": mujoco.__version__, "numpy": np.__version__}


def _dataset_id(path: Path) -> str:
    """A valid Minari dataset id from the folder name ('[-_\\w]+-v<n>')."""
    name = re.sub(r"[^-_\w]", "_", path.name).strip("-_") or "dataset"
    name = re.sub(r"-v\d+$", "", name)
    return f"{name}-v0"


@contextlib.contextmanager
def _minari_root(folder: Path) -> Iterator[None]:
    """Point Minari at `folder` for the duration of the block, then restore the setting."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(folder)
    try:
        yield
    finally:
        if previous is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def _write_with_minari(staged: Path, episodes: Sequence[Episode], *, env_id: str, record: dict) -> None:
    import minari
    from minari.data_collector import EpisodeBuffer

    from cdpc.envs import make_env

    buffers = [
        EpisodeBuffer(id=i, seed=ep.seed, observations=ep.observations, actions=ep.actions,
                      rewards=ep.rewards, terminations=ep.terminations, truncations=ep.truncations)
        for i, ep in enumerate(episodes)
    ]
    env = make_env(env_id)
    try:
        with _minari_root(staged.parent), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # Minari nags about optional fields
            dataset = minari.create_dataset_from_buffers(
                dataset_id=staged.name, buffer=buffers, env=env, algorithm_name="cdpc.data.collect",
                author="cdpc", code_permalink=f"cdpc {record['versions']['cdpc']}",
                description=f"cdpc dataset of {env_id}: expert/uniform-random mixture",
            )
        dataset.storage.update_episode_metadata([{"behaviour": ep.behaviour} for ep in episodes])
        dataset.storage.update_metadata({"cdpc": record})
    finally:
        env.close()


def _replace_folder(new: Path, target: Path) -> None:
    """Move folder `new` to `target`, replacing a previous dataset there."""
    if not target.exists():
        os.replace(new, target)
        return
    retired = target.parent / f".{target.name}.replaced-{os.getpid()}"
    shutil.rmtree(retired, ignore_errors=True)
    os.replace(target, retired)
    os.replace(new, target)
    shutil.rmtree(retired, ignore_errors=True)


def _json_default(value: Any):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (Path, os.PathLike)):
        return str(value)
    raise TypeError(f"{value!r} of type {type(value).__name__} is not JSON-serialisable")


def _sha256(file: Path) -> str:
    digest = hashlib.sha256()
    with open(file, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# --------------------------------------------------------------------------- checking


def read_record(path: str | os.PathLike) -> dict:
    """The cdpc record of the dataset at `path` (cheap: reads cdpc.json only)."""
    path = Path(path)
    sidecar = path / SIDECAR
    if not path.is_dir():
        raise DatasetCorruptError(f"no dataset at {path}: not a folder")
    if not sidecar.is_file():
        raise DatasetCorruptError(f"{sidecar} is missing: {path} is not a complete cdpc dataset "
                                  "(an interrupted write, or not written by cdpc.data.write_dataset)")
    try:
        record = json.loads(sidecar.read_text())
    except (OSError, ValueError) as error:
        raise DatasetCorruptError(f"{sidecar} is unreadable: {error}") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise DatasetCorruptError(f"{sidecar} is not a {FORMAT} record")
    return record


def check_metadata(path: str | os.PathLike, expected: dict) -> None:
    """Raise DatasetMismatchError if the dataset at `path` was made with other params.

    Every key of `expected` must be recorded with an equal value (nested dicts compared key
    by key, reported by dotted path); recorded keys not in `expected` are not compared.
    """
    record = read_record(path)
    expected = json.loads(json.dumps(expected, default=_json_default))
    differing = [f"{key}: expected {want!r}, found {have!r}"
                 for key, want, have in _differences(expected, record)]
    if differing:
        raise DatasetMismatchError(f"{Path(path) / SIDECAR} was made with other params; "
                                   f"differing keys: {'; '.join(differing)}")


_MISSING = "<missing>"


def _differences(expected: dict, recorded: dict, prefix: str = "") -> Iterable[tuple[str, Any, Any]]:
    for key, want in expected.items():
        have = recorded.get(key, _MISSING) if isinstance(recorded, dict) else _MISSING
        if isinstance(want, dict) and isinstance(have, dict):
            yield from _differences(want, have, f"{prefix}{key}.")
        elif want != have:
            yield f"{prefix}{key}", want, have


def verify_files(path: str | os.PathLike) -> dict:
    """Check the dataset's files against the hashes in cdpc.json; return the record."""
    path = Path(path)
    record = read_record(path)
    for name, digest in record.get("files", {}).items():
        file = path / name
        if not file.is_file():
            raise DatasetCorruptError(f"{file} is missing")
        if _sha256(file) != digest:
            raise DatasetCorruptError(f"{file} is truncated or altered: its SHA-256 does not match {path / SIDECAR}")
    return record


# --------------------------------------------------------------------------- reading (package-internal)


def read_episode_fields(path: str | os.PathLike, fields: Sequence[str],
                        expected_metadata: dict | None = None) -> tuple[dict, dict[str, list[np.ndarray]]]:
    """(record, {field: per-episode arrays}) of a verified dataset, through Minari's loader.

    Package-internal: the public readers (`firewall`, `source`) choose the fields, which is
    how the learner's view never contains rewards. The Minari dataset object is local here
    and never handed out.
    """
    path = Path(path)
    if expected_metadata is not None:
        check_metadata(path, expected_metadata)
    record = verify_files(path)
    import minari

    try:
        dataset = minari.MinariDataset(path / "data")
        if dataset.total_episodes != record["n_episodes"] or dataset.total_steps != record["n_transitions"]:
            raise DatasetCorruptError(f"{path / 'data'} holds {dataset.total_episodes} episodes / {dataset.total_steps} "
                                      f"steps, {path / SIDECAR} says {record['n_episodes']} / {record['n_transitions']}")
        arrays: dict[str, list[np.ndarray]] = {name: [] for name in fields}
        episode_fields = [f for f in fields if f not in ("behaviour", "seed")]
        for episode in dataset.iterate_episodes():
            for name in episode_fields:
                arrays[name].append(np.asarray(getattr(episode, name)))
        if {"behaviour", "seed"} & set(fields):
            for info in dataset.storage.get_episode_metadata(range(dataset.total_episodes)):
                for name in {"behaviour", "seed"} & set(fields):
                    arrays[name].append(info[name])
    except DatasetCorruptError:
        raise
    except Exception as error:  # h5py/Minari errors on a damaged file
        raise DatasetCorruptError(f"{path / 'data'} cannot be read by Minari: {type(error).__name__}: {error}") from None
    return record, arrays


def user_metadata(record: dict) -> dict:
    """The record without the file hashes and format tag (what dataset views carry)."""
    return {k: v for k, v in record.items() if k not in ("files", "format")}
