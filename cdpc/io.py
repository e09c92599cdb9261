"""Write files so that a killed process never leaves a half-written artefact, and check them on load.

Everything is written to a temporary file beside the target and renamed over it: a reader
sees the old file or the new one, never a torn one. The temporary files share one pattern
(`TEMP_PREFIX`): the ones a killed write leaves behind are found and removed by
`remove_temp_files`, before they enter an output's DVC hash.

Model files and checkpoints carry the SHA-256 of their bytes, recorded when they were
written in a sidecar `<file>.sha256` (`write_torch`, `write_bytes_verified`), and are checked
against it on load (`load_torch`, `verify_file`): a flipped byte, a truncated file or a file
without a recorded hash raises `CorruptFileError`, one line that names the file and the DVC
stage that remakes it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import re
import shutil
import tempfile
import types
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

TEMP_PREFIX = ".cdpc-tmp-"  # every temporary file of atomic_path: .cdpc-tmp-<name>.<random><suffix>
DIGEST_SUFFIX = ".sha256"  # the sidecar of a verified file: <name>.sha256, the hex digest and "\n"
_LEGACY_TEMP = re.compile(r"\.(?P<name>.+)\.[a-z0-9_]{8}(?P<suffix>\.[^.]*)?")  # atomic_path's names before TEMP_PREFIX
_HEX_DIGEST = re.compile(r"[0-9a-f]{64}")
_CHUNK = 1 << 20


class CorruptFileError(RuntimeError):
    """A verified file is missing, has no recorded hash, or its bytes differ from the recorded hash.

    str(error) is one line: the file, what is wrong, and the DVC stage that remakes it.
    Attributes: `path` (as given), `problem` (the middle part), `stage` (the stage's name, or None).
    """

    def __init__(self, path: str | os.PathLike, problem: str, *, kind: str = "corrupt file"):
        self.path = Path(path)
        self.problem = problem
        self.stage = producing_stage(path)
        remedy = f"`dvc repro {self.stage}` remakes it" if self.stage else "rerunning the stage that writes it remakes it"
        super().__init__(f"{kind} {_shown(path)}: {problem}; {remedy}")


# --------------------------------------------------------------------------- atomic writes


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success rename it to `path`.

    The temporary file is named `TEMP_PREFIX + name + ".<random>" + suffix` (the suffix kept:
    libraries that append one to a path without it find it there).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f"{TEMP_PREFIX}{target.name}.", suffix=target.suffix)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    finally:
        tmp_path.unlink(missing_ok=True)


def is_temp_file(name: str) -> bool:
    """Whether a file name is a temporary file of atomic_path (this one's pattern, or the one before it)."""
    if name.startswith(TEMP_PREFIX):
        return True
    legacy = _LEGACY_TEMP.fullmatch(name)
    return bool(legacy) and (legacy["suffix"] or "") == Path(legacy["name"]).suffix


def remove_temp_files(path: str | os.PathLike) -> list[Path]:
    """Delete the temporary files killed writes left in the folder `path`, recursively; returns them, sorted.

    For a file `path` (or one that does not exist yet) the temporary files of writes to it,
    beside it, are removed. Symbolic links are not followed.
    """
    path = Path(path)
    removed: list[Path] = []
    if path.is_dir() and not path.is_symlink():
        for folder, dirs, files in os.walk(path):
            for name in list(dirs):
                if name.startswith(TEMP_PREFIX):
                    dirs.remove(name)
                    shutil.rmtree(Path(folder) / name, ignore_errors=True)
                    removed.append(Path(folder) / name)
            removed += [Path(folder) / name for name in files if is_temp_file(name)]
    elif path.parent.is_dir():
        removed += [p for p in path.parent.iterdir() if (p.is_file() or p.is_symlink())
                    and (p.name.startswith(f"{TEMP_PREFIX}{path.name}.")
                         or (is_temp_file(p.name) and p.name.startswith(f".{path.name}.")))]
    for file in removed:
        if not file.is_dir() or file.is_symlink():
            file.unlink(missing_ok=True)
    return sorted(removed)


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path: str | os.PathLike, data: Any) -> None:
    write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


# --------------------------------------------------------------------------- verified files


def digest_path(path: str | os.PathLike) -> Path:
    """The sidecar that holds the SHA-256 of `path`: `<path>.sha256`."""
    path = Path(path)
    return path.with_name(path.name + DIGEST_SUFFIX)


def write_bytes_verified(path: str | os.PathLike, data: bytes) -> str:
    """Write `data` to `path` atomically with its SHA-256 in `<path>.sha256`; returns the hex digest.

    Order: the payload goes to its temporary file, then the digest is renamed into place, then
    the payload. A kill in between leaves the new digest beside the old payload (or beside no
    payload): a mismatch that the next load reports, never a stale digest that passes. (Unless
    the old payload is the same bytes, when the digest is right anyway.)
    """
    data = bytes(data)
    digest = hashlib.sha256(data).hexdigest()
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
        write_text(digest_path(path), digest + "\n")
    return digest


def verify_file(path: str | os.PathLike) -> str:
    """Check `path` against the SHA-256 recorded when it was written; returns the hex digest.

    Raises CorruptFileError when the file is missing, has no (readable) recorded hash, or its
    bytes hash to something else.
    """
    path = Path(path)
    if not path.is_file():
        raise CorruptFileError(path, "the file does not exist", kind="missing file")
    sha = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(_CHUNK):
            sha.update(chunk)
    _check_digest(path, sha.hexdigest())
    return sha.hexdigest()


def read_bytes_verified(path: str | os.PathLike) -> bytes:
    """The bytes of `path`, checked against its recorded SHA-256 (CorruptFileError otherwise)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        raise CorruptFileError(path, "the file does not exist", kind="missing file") from None
    _check_digest(path, hashlib.sha256(data).hexdigest())
    return data


def _check_digest(path: Path, actual: str) -> None:
    sidecar = digest_path(path)
    try:
        recorded = sidecar.read_text().strip()
    except FileNotFoundError:
        raise CorruptFileError(path, f"no SHA-256 was recorded when it was written (no {sidecar.name} beside it)",
                               kind="unverified file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise CorruptFileError(path, f"its recorded SHA-256 ({sidecar.name}) cannot be read ({err!r})") from None
    if not _HEX_DIGEST.fullmatch(recorded):
        raise CorruptFileError(path, f"its recorded SHA-256 ({sidecar.name}) is not a SHA-256 hex digest")
    if recorded != actual:
        raise CorruptFileError(path, "its SHA-256 differs from the one recorded when it was written")


# --------------------------------------------------------------------------- torch files


class _ValuePickler(pickle._Pickler):
    """A pickler whose output depends only on the values, not on which strings are the same object.

    pickle writes a string once and refers back to it wherever the *same object* recurs. A
    training state restored from disk holds other string objects (its log's keys, the
    optimiser's state keys) than one built in memory, which share interned literals: the same
    values, other bytes. Here equal strings are always written as one.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._strings: dict[str, str] = {}

    def save(self, obj, save_persistent_id=True):
        if type(obj) is str:
            obj = self._strings.setdefault(obj, obj)
        return super().save(obj, save_persistent_id)


_value_pickle = types.ModuleType("cdpc_value_pickle")  # torch.save's pickle_module: what it uses is .Pickler
_value_pickle.Pickler = _ValuePickler


def torch_bytes(obj: Any) -> bytes:
    """The bytes `write_torch` writes for `obj`: the same for the same values, whatever their history.

    torch.save names the records inside its zip after the file it writes to (a temporary file
    with a random name would make every save of the same tensors another file, and another
    DVC hash, rerunning every stage downstream); saved to memory they are always "archive".
    """
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer, pickle_module=_value_pickle)
    return buffer.getvalue()


def write_torch(path: str | os.PathLike, obj: Any) -> str:
    """`torch.save(obj)` to `path` atomically, byte-stable, its SHA-256 recorded; returns the hex digest."""
    return write_bytes_verified(path, torch_bytes(obj))


def load_torch(path: str | os.PathLike, **torch_load_kwargs) -> Any:
    """`torch.load(path, **torch_load_kwargs)` of a file `write_torch` wrote, verified first.

    Raises CorruptFileError (before unpickling anything) when the file is missing, has no
    recorded SHA-256, or its bytes differ from it.
    """
    import torch

    return torch.load(io.BytesIO(read_bytes_verified(path)), **torch_load_kwargs)


# --------------------------------------------------------------------------- which stage remakes a file


def _dvc_root(path: Path) -> Path | None:
    for folder in path.parents:
        if (folder / ".dvc").is_dir():
            return folder
    return None


def _shown(path: str | os.PathLike) -> str:
    """`path` relative to its DVC project (as dvc.yaml names it) when inside one, else as given."""
    absolute = Path(os.path.abspath(path))
    root = _dvc_root(absolute)
    return absolute.relative_to(root).as_posix() if root else str(path)


def producing_stage(path: str | os.PathLike) -> str | None:
    """The address of the DVC stage whose output holds `path` (`dvc repro` takes it), or None.

    None when `path` is in no DVC project, in no stage's output, or DVC cannot be read.
    Asked of DVC itself (its outputs by path), so it follows dvc.yaml as it changes.
    """
    absolute = Path(os.path.abspath(path))
    root = _dvc_root(absolute)
    if root is None:
        return None
    import logging
    import warnings

    logger = logging.getLogger("dvc")
    level = logger.level
    logger.setLevel(logging.CRITICAL)  # DVC's own complaints would break the one-line message
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # DVC 3.67 warns of its own deprecations, hundreds of times
            from dvc.repo import Repo

            # no_scm: the question needs no git (a copy of the project may not be a repository)
            with Repo(os.fspath(root), config={"core": {"no_scm": True}}) as repo:
                outs = repo.find_outs_by_path(os.fspath(absolute), strict=False)
                stage = max(outs, key=lambda out: len(out.fs_path)).stage
                dvcfile = os.path.relpath(stage.dvcfile.path, root)  # stage.addressing is relative to the cwd
                return stage.name if dvcfile == "dvc.yaml" else f"{Path(dvcfile).as_posix()}:{stage.name}"
    except Exception:  # no output holds it, a broken dvc.yaml, no dvc installed...
        return None
    finally:
        logger.setLevel(level)
