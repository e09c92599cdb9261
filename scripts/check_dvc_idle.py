"""Stop `make repro` (and `make smoke`, `make paper`) in one line while DVC already runs here.

A running `dvc repro` locks the outputs of the stage it runs, and the dependencies it reads,
in `.dvc/tmp/rwlock`. A second `dvc repro` that reaches a locked stage stops with DVC's own
message: the PID printed once per locked output, and the one output it names is whichever
DVC met first (a stage's CSV, say), not the stage. This check runs before DVC starts and
names the running command and the stages it holds. DVC itself forgets a dead process's
locks; so does this check.

Usage: python scripts/check_dvc_idle.py [PROJECT_ROOT]   (exit 1 when DVC is running)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import psutil


def running_dvc(root: Path) -> dict[int, dict]:
    """Live processes in the lock file: pid -> {"cmd": ..., "writes": [paths], "reads": [paths]}."""
    lock_file = root / ".dvc" / "tmp" / "rwlock"
    try:
        lock = json.loads(lock_file.read_text() or "{}")
    except FileNotFoundError:
        return {}
    holders: dict[int, dict] = {}
    for mode, key in (("write", "writes"), ("read", "reads")):
        for path, info in lock.get(mode, {}).items():
            # a read lock lists its holders; a write lock is held by one
            for holder in info if isinstance(info, list) else [info]:
                if psutil.pid_exists(holder["pid"]):
                    entry = holders.setdefault(holder["pid"], {"cmd": holder["cmd"], "writes": [], "reads": []})
                    entry[key].append(path)
    return holders


def stage_of_output(root: Path) -> dict[str, str]:
    """Every output path dvc.yaml declares -> the name of its stage (items included)."""
    from dvc.repo import Repo  # slow to import: only when a lock is held

    with Repo(str(root)) as repo:
        return {str(Path(out.fs_path).resolve()): stage.name for stage in repo.index.stages for out in stage.outs}


def busy_message(root: Path) -> str | None:
    """One line naming every DVC command running in `root` and its stages, or None when idle."""
    holders = running_dvc(root)
    if not holders:
        return None
    stages = stage_of_output(root)
    parts = []
    for pid, entry in sorted(holders.items()):
        held = sorted({stages[p] for p in (str(Path(w).resolve()) for w in entry["writes"]) if p in stages})
        doing = f"running stage(s) {', '.join(held)}" if held else "reading the pipeline"
        parts.append(f"PID {pid} `{entry['cmd']}` is {doing}")
    return (f"DVC is already running in {root}: {'; '.join(parts)}. Wait for it to finish, "
            f"or stop it (kill PID), then run this again")


def main(argv: list[str]) -> int:
    root = Path(argv[0] if argv else ".").resolve()
    message = busy_message(root)
    if message:
        print(message, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
