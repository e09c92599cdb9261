"""Resumable training loops: a training state beside the checkpoints, matched by a run id.

A long loop (the decoder of Eq. 5, DCC's and CMD's maps, the naive method's action encoder)
saves with each checkpoint everything it needs to go on: the weights of what it trains, the
optimisers, its sampling generator, torch's global random state, its log so far and the
step. A later call with the same run id (settings, seed, a fingerprint of the data) goes on
from there and ends bit-identical to an uninterrupted run; a call with another run id
starts afresh (`read_state` returns None) and the caller clears its stale checkpoints.

Every file here is verified by the SHA-256 recorded when it was written (cdpc.io). A state
or checkpoint that fails the check (corrupt, or written before hashes were recorded) is not
resumed from: the run starts afresh with a warning, so rerunning the stage remakes every file.
The state is saved byte-stable (cdpc.io.write_torch): a resumed run writes the very bytes of
an uninterrupted one, and its output folder keeps its DVC hash.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Callable

import pandas as pd
import torch

from cdpc.io import DIGEST_SUFFIX, CorruptFileError, atomic_path, load_torch, verify_file, write_torch

STATE_FILE = "training_state.pt"
LOG_FILE = "training_log.csv"
STATE_FORMAT = "cdpc-training-state/1"  # a state of another format (or none) is not resumed
CHECKPOINTS = "checkpoints"  # the folder of a run's checkpoints, inside its out_dir


def checkpoint_file(out_dir: str | Path, name: str, step: int, digits: int = 5) -> Path:
    """out_dir/checkpoints/<name>_<step>.pt, the step zero-padded to `digits`: what a loop saves at `step`."""
    return Path(out_dir) / CHECKPOINTS / f"{name}_{int(step):0{digits}d}.pt"


def checkpoint_steps(out_dir: str | Path, name: str) -> list[int]:
    """The steps of the checkpoints of `name` in out_dir, ascending (0 = untrained, where saved)."""
    tails = (path.stem[len(name) + 1:] for path in (Path(out_dir) / CHECKPOINTS).glob(f"{name}_*.pt"))
    return sorted(int(tail) for tail in tails if tail.isdigit())


def _plain(run_id: dict) -> dict:
    return json.loads(json.dumps(run_id))  # tuples -> lists: what a saved state holds


def read_state(out_dir: str | Path, run_id: dict) -> dict | None:
    """The training state saved in `out_dir` by a run of this `run_id`, else None.

    A state that fails its SHA-256 check is None too, with a warning: resuming from it could
    not be trusted, and raising would make every rerun of the stage fail the same way.
    """
    path = Path(out_dir) / STATE_FILE
    if not path.exists():
        return None
    try:
        state = load_torch(path, map_location="cpu", weights_only=True)
    except CorruptFileError as err:
        warnings.warn(f"not resuming: {err}", RuntimeWarning, stacklevel=2)
        return None
    matches = state.get("format") == STATE_FORMAT and state.get("run_id") == _plain(run_id)
    return state if matches else None


def resume_or_start(out_dir: str | Path, run_id: dict, *, modules: dict, optimizers: dict,
                    generator: torch.Generator, stale: str, save_start: Callable[[], None]) -> tuple[list[dict], int]:
    """Go on from a matching saved state — its (log, step) — or start: ([], 0).

    Starting removes the checkpoints of another run (`stale`: a glob in out_dir/checkpoints)
    with their recorded hashes and calls `save_start()` (which writes the step-0 checkpoint).
    A matching state is only resumed from if every checkpoint it leaves in place passes its
    SHA-256 check (a resumed run does not rewrite the earlier ones); else the run starts afresh.
    """
    checkpoints = Path(out_dir) / "checkpoints"
    state = read_state(out_dir, run_id)
    if state is not None:
        try:
            for path in sorted(checkpoints.glob(stale)):
                verify_file(path)
        except CorruptFileError as err:
            warnings.warn(f"not resuming: {err}", RuntimeWarning, stacklevel=2)
        else:
            return restore(state, modules, optimizers, generator)
    for path in [*checkpoints.glob(stale), *checkpoints.glob(stale + DIGEST_SUFFIX)]:
        path.unlink(missing_ok=True)
    save_start()
    return [], 0


def restore(state: dict, modules: dict, optimizers: dict, generator: torch.Generator) -> tuple[list[dict], int]:
    """Load a state read by `read_state` into the loop's objects; returns (log, step)."""
    for name, module in modules.items():
        module.load_state_dict(state["modules"][name])
    for name, optimizer in optimizers.items():
        optimizer.load_state_dict(state["optimizers"][name])
    generator.set_state(state["generator"])
    torch.set_rng_state(state["torch_rng"])
    return state["log"], state["step"]


def write_state(out_dir: str | Path, run_id: dict, *, modules: dict, optimizers: dict, generator: torch.Generator,
                log: list[dict], step: int) -> None:
    """Save the loop's state after `step` steps (atomically: a kill leaves the previous one)."""
    write_torch(Path(out_dir) / STATE_FILE,
                {"format": STATE_FORMAT, "run_id": _plain(run_id), "modules": {k: m.state_dict() for k, m in modules.items()},
                 "optimizers": {k: o.state_dict() for k, o in optimizers.items()},
                 "generator": generator.get_state(), "torch_rng": torch.get_rng_state(), "log": log, "step": step})


def write_log(path: str | Path, rows: list[dict], columns: tuple[str, ...]) -> pd.DataFrame:
    """The per-step log as a CSV (6 significant digits); returns it as a DataFrame."""
    frame = pd.DataFrame(rows, columns=list(columns))
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")
    return frame
