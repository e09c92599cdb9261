"""The pipeline built one stage at a time (`dvc repro`) and by cdpc.distributed: wall times, same bytes? (issue 15)

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_distributed.py [--profile smoke] [--workers 2 | --address A]
        [--tasks TASK ...] [--seeds SEED ...] [--keep DIR [--reuse-sequential]] [TARGETS ...]

Makes two fresh copies of the project's files as git sees them (uncommitted edits included),
params.yaml set to the profile (cut to --tasks and --seeds as cdpc-profile cuts it), each a git
repository of one commit with a DVC cache of its own. Builds TARGETS (default: the whole
pipeline) in the first with `dvc repro`, then in the second with `python -m cdpc.distributed run
--workers N` (or `--address`), one after the other on this machine, and prints both wall times
and their ratio. Checks that a `dvc repro` after the runner recomputes nothing, and compares
every file under metrics/ and figures/ byte for byte, naming those that differ, and each stage's
dvc.lock entry (its code, params and inputs; its outputs but the executed notebook). The copies
are removed unless --keep names a folder for them. --reuse-sequential takes the sequential half
from an earlier run into the same --keep folder (it is the long half); the dvc.lock comparison
then shows whether that run had the same code, params and inputs.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from cdpc import profiles
from cdpc.paths import project_root


def fresh_copy(root: Path, dest: Path, params: dict) -> Path:
    """The files of `root` that git sees in `dest`, params.yaml = `params`, committed, a cache of its own."""
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root,
                            capture_output=True, text=True, check=True).stdout.splitlines()
    for name in (name for name in listed if (root / name).is_file()):  # as git sees them; not deleted ones
        (dest / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / name, dest / name)
    (dest / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    (dest / ".dvc" / "config.local").write_text(f"[cache]\n    dir = {dest / '.dvc' / 'cache'}\n")
    env = {**os.environ, "GIT_AUTHOR_NAME": "bench", "GIT_AUTHOR_EMAIL": "b@b", "GIT_COMMITTER_NAME": "bench",
           "GIT_COMMITTER_EMAIL": "b@b"}
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "bench"]):
        subprocess.run(cmd, cwd=dest, check=True, env=env)
    return dest


def build(project: Path, command: list[str], log: Path) -> float:
    """Seconds `command` takes in `project` (its output to `log`); it must succeed."""
    env = {**os.environ, "PATH": f"{os.path.dirname(sys.executable)}{os.pathsep}{os.environ['PATH']}"}
    start = time.perf_counter()
    with open(log, "w") as out:
        done = subprocess.run(command, cwd=project, env=env, stdout=out, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed in {project}; see {log}")
    return seconds


def lock_entries(project: Path) -> dict[str, dict]:
    """dvc.lock's stages, each less the executed notebook among its outputs (it holds run times)."""
    stages = yaml.safe_load((project / "dvc.lock").read_text())["stages"]
    return {name: {**entry, "outs": [out for out in entry.get("outs", []) if not out["path"].endswith(".ipynb")]}
            for name, entry in stages.items()}


def file_hashes(project: Path) -> dict[str, str]:
    return {str(path.relative_to(project)): hashlib.sha256(path.read_bytes()).hexdigest()
            for folder in ("metrics", "figures") for path in sorted((project / folder).rglob("*")) if path.is_file()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("targets", nargs="*", help="dvc.yaml stages (default: the whole pipeline)")
    parser.add_argument("--profile", default="smoke", help="profiles/<name>.yaml, or 'default' (params.yaml as it is)")
    parser.add_argument("--tasks", nargs="+", metavar="TASK", help="only these tasks (as cdpc-profile --tasks)")
    parser.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="only these learning seeds")
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, default=2, help="the runner's local engine: this many CPUs")
    engine.add_argument("--address", default=None, help="or a running Ray cluster to join (e.g. auto)")
    parser.add_argument("--keep", default=None, help="build the copies here and keep them")
    parser.add_argument("--reuse-sequential", action="store_true",
                        help="take the sequential half from an earlier run into --keep (its time in sequential.seconds)")
    args = parser.parse_args()
    if args.reuse_sequential and not args.keep:
        parser.error("--reuse-sequential needs --keep: the folder of the earlier run")
    root = project_root()
    params = profiles.merged_params(root, args.profile, args.tasks, args.seeds)  # refused here if bad
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_distributed_"))
    base.mkdir(parents=True, exist_ok=True)
    sequential, timing = base / "sequential", base / "sequential.seconds"
    if args.reuse_sequential and timing.exists():
        seconds_sequential = float(timing.read_text())
        print(f"dvc repro (one stage at a time), the earlier run in {sequential}: {seconds_sequential:.0f} s")
    else:
        shutil.rmtree(sequential, ignore_errors=True)
        fresh_copy(root, sequential, params)
        seconds_sequential = build(sequential, [sys.executable, "-m", "dvc", "repro", *args.targets],
                                   base / "sequential.log")
        timing.write_text(f"{seconds_sequential:.1f}\n")
        print(f"dvc repro (one stage at a time): {seconds_sequential:.0f} s", flush=True)
    shutil.rmtree(base / "parallel", ignore_errors=True)
    shutil.rmtree(base / "shared", ignore_errors=True)
    parallel = fresh_copy(root, base / "parallel", params)
    # As on a cluster: the work dir and the DVC remote in "shared storage" beside the copies.
    engine = ["--address", args.address] if args.address else ["--workers", str(args.workers)]
    runner = [sys.executable, "-m", "cdpc.distributed", "run", *engine, "--work-dir", str(base / "shared" / "work"),
              "--remote", str(base / "shared" / "remote"), *args.targets]
    seconds_parallel = build(parallel, runner, base / "parallel.log")
    print(f"cdpc.distributed run {' '.join(engine)}: {seconds_parallel:.0f} s "
          f"({seconds_parallel / seconds_sequential:.0%} of the sequential run)", flush=True)
    seconds_restore = build(parallel, [sys.executable, "-m", "dvc", "repro", *args.targets], base / "restore.log")
    recomputed = (base / "restore.log").read_text().count("Running stage '")
    status = subprocess.run([sys.executable, "-m", "dvc", "status"], cwd=parallel, capture_output=True, text=True)
    print(f"then dvc repro in the runner's workspace: {recomputed} stages recomputed, {seconds_restore:.0f} s; "
          f"dvc status: {status.stdout.strip().splitlines()[-1] if status.stdout.strip() else status.stderr.strip()}")
    one, other = file_hashes(sequential), file_hashes(parallel)
    differ = sorted(path for path in one.keys() | other.keys() if one.get(path) != other.get(path))
    print(f"metrics and figures: {len(one)} files, {len(differ)} differ" + "".join(f"\n  {p}" for p in differ))
    one, other = lock_entries(sequential), lock_entries(parallel)
    differ = sorted(name for name in one.keys() | other.keys() if one.get(name) != other.get(name))
    print(f"dvc.lock: {len(one)} stages, {len(differ)} differ in code, params, inputs or outputs"
          + "".join(f"\n  {name}" for name in differ))
    if not args.keep:
        shutil.rmtree(base)


if __name__ == "__main__":
    main()
