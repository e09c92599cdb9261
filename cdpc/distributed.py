"""The pipeline on Ray: independent stages run at once, each by DVC in a checkout of its own.

    python -m cdpc.distributed run [TARGETS ...] [--workers N | --address ADDR] [--remote R] [--work-dir D]
    python -m cdpc.distributed collect [--work-dir D] [--remote R]

DVC keeps doing all of a stage's work; Ray only decides where and when. `run`:

1. takes a **snapshot** of the workspace as git sees it (tracked files and untracked ones git
   does not ignore, uncommitted edits included) into a bare repository in the work dir, so that
   every worker runs the very code and params of the workspace;
2. reads DVC's own **stage graph** for the targets (default: the whole pipeline) and asks DVC
   which stages are up to date; their cached outputs are pushed to the **DVC remote**;
3. submits every stage as a **Ray task** whose arguments are the tasks of the stages it reads,
   so that Ray starts it once they have ended (with the CPUs of its dvc.yaml `meta: cpus`,
   default 1, `all` for a whole machine's, and a GPU where `meta: gpu` says it can use one and
   the engine has one). The task
   clones the snapshot into a checkout kept per stage, brings in the finished stages it reads
   (their dvc.lock entries, their cached outputs pulled from the remote, their uncached ones
   unpacked), runs `dvc repro --single-item`, pushes the outputs and packs the uncached ones
   (figures and metrics, which DVC does not store);
4. **collects** the finished stages into the workspace the same way, every half minute and at
   the end: their dvc.lock entries merged in, their outputs pulled and unpacked. Every output
   here is `persist`, which DVC never saves to its run-cache, so a stage's own dvc.lock entry is
   what carries it; afterwards `dvc status` is clean and `dvc repro` recomputes nothing.

Faults. A worker that dies mid-stage is retried by Ray in the same checkout, where the stage's
runner (cdpc.stage) resumes a resumable stage from its checkpoint. A stage that fails is
reported with its log, the stages that read it are not started, and independent ones go on.
Outputs reach the remote and the work dir only once their stage has succeeded (DVC pushes
from its cache; packs are written whole, then renamed). Running the command again after any
failure runs what is left: collected stages are up to date in the workspace, and those a stopped
head had finished but not collected yet are collected first. One runner at a time collects into
a workspace; a second is refused.

A stage that is up to date in the workspace but reads a stage that reruns is rerun too when
the outputs it reads change, and skipped when they come out the same (as `dvc repro` does).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import heapq
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from cdpc.stage import TIMES_FILE  # cdpc.stage's log of stage wall times, a CSV file

LOCK_FILE = "dvc.lock"
REMOTE_NAME = "cdpc-distributed"  # the name the runner gives its remote in every repo it drives
DEFAULT_WORK_DIR = Path(".cdpc") / "distributed"
RETRIES = 2  # of a task whose worker died (or whose stage was killed by a signal)
# Collecting rewrites the workspace's dvc.lock (~1.3 s for the smoke pipeline's, ~7 s for the
# default profile's 1 MB), whether for one finished stage or for several: so in batches. The
# finished stages a stopped runner had not collected yet are in its work dir, where the next
# `run` or a `collect` finds them (`_left_over`).
COLLECT_EVERY_S = 30.0


class StageFailed(Exception):
    """A stage's command failed: the message names the stage and its log."""


class StageKilled(Exception):
    """A stage's process died from a signal (its worker, or the OOM killer): Ray retries it."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """Where a run keeps its things; every path must be reachable from every worker."""

    work_dir: Path  # the snapshot repository, the checkouts, the logs, the packs and the results
    remote: dict  # the DVC remote's config: {"url": ...} and any of its options

    @property
    def snapshots(self) -> Path:
        return self.work_dir / "snapshot.git"

    def checkout(self, address: str) -> Path:
        return self.work_dir / "checkouts" / _file_name(address)

    def log(self, address: str) -> Path:
        return self.work_dir / "logs" / f"{_file_name(address)}.log"

    def pack(self, address: str) -> Path:
        return self.work_dir / "packs" / f"{_file_name(address)}.tar"

    def result(self, commit: str, address: str) -> Path:
        return self.work_dir / "runs" / commit / f"{_file_name(address)}.json"

    def started(self, commit: str, address: str) -> Path:
        return self.work_dir / "runs" / commit / f"{_file_name(address)}.started"


def _file_name(address: str) -> str:
    return address.replace("/", "_").replace("@", "__")


def _dvc_config(remote: dict) -> dict:
    """The config override that gives a repo the runner's remote as its default (nothing on disk)."""
    return {"core": {"remote": REMOTE_NAME}, "remote": {REMOTE_NAME: dict(remote)}}


def _repo(root: Path, remote: dict):
    from dvc.repo import Repo

    return Repo(str(root), config=_dvc_config(remote))


@contextlib.contextmanager
def _dvc_files_parsed_once():
    """Within it, DVC parses each dvc.yaml and dvc.lock once, not once per target.

    For every target it collects (a pull, a push, a stage with its upstream), DVC loads the
    files afresh (~0.7 s a target at the smoke pipeline's dvc.lock, more at the default
    profile's): a pull of 12 stages into the smoke workspace took 9.6 s as a process, 1.9 s
    with each file parsed once. Nothing writes the files inside the block.
    """
    from unittest import mock

    import dvc.dvcfile

    load, loaded = dvc.dvcfile.load_file, {}

    def load_once(repo, path, **kwargs):
        key = (id(repo), os.fspath(path), repr(sorted(kwargs.items())))
        if key not in loaded:
            loaded[key] = load(repo, path, **kwargs)
        return loaded[key]

    with mock.patch.object(dvc.dvcfile, "load_file", load_once):
        yield


def _git(*args: str, cwd: Path, env: dict | None = None) -> str:
    done = subprocess.run(["git", *args], cwd=cwd, env={**os.environ, **(env or {})}, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"git {' '.join(args)} failed in {cwd}: {done.stderr.strip()}")
    return done.stdout.strip()


# --- the workspace's side -------------------------------------------------------------------

def snapshot(workspace: Path, settings: Settings) -> str:
    """The workspace as git sees it, as a commit in the work dir's bare repository: its id."""
    identity = {"GIT_AUTHOR_NAME": "cdpc", "GIT_AUTHOR_EMAIL": "cdpc@localhost",
                "GIT_COMMITTER_NAME": "cdpc", "GIT_COMMITTER_EMAIL": "cdpc@localhost"}
    with tempfile.TemporaryDirectory() as tmp:
        index = {"GIT_INDEX_FILE": str(Path(tmp) / "index")}  # the user's index is left alone
        head = subprocess.run(["git", "rev-parse", "--verify", "-q", "HEAD"], cwd=workspace, capture_output=True,
                              text=True).stdout.strip()
        if head:
            _git("read-tree", head, cwd=workspace, env=index)
        _git("add", "-A", cwd=workspace, env=index)
        tree = _git("write-tree", cwd=workspace, env=index)
    parents = ["-p", head] if head else []
    commit = _git("commit-tree", tree, *parents, "-m", "cdpc.distributed snapshot", cwd=workspace, env=identity)
    if not settings.snapshots.exists():
        settings.snapshots.mkdir(parents=True)
        _git("init", "-q", "--bare", cwd=settings.snapshots)
    _git("push", "-q", str(settings.snapshots), f"{commit}:refs/snapshots/{commit}", cwd=workspace)
    return commit


@dataclasses.dataclass
class Plan:
    """The stages of a run: what each reads, which were up to date, what each asks of a worker."""

    upstream: dict[str, set[str]]  # stage -> the stages whose outputs it reads (within the run)
    reads: dict[str, set[str]]  # stage -> the paths it depends on
    stale: set[str]  # not up to date in the workspace
    cached: dict[str, set[str]]  # stage -> its outputs in DVC's cache (the others are files git keeps)
    resources: dict[str, dict]  # stage -> {"num_cpus": .., "num_gpus": ..}
    lock: dict[str, dict]  # the workspace's dvc.lock entries when the run started
    minutes: dict[str, float] = dataclasses.field(default_factory=dict)  # rough wall times (meta default_minutes)

    def order(self) -> list[str]:
        """The stages, each after those it reads; of those ready, the one with the longest chain
        of stages (rough minutes) still to run after it first, so that Ray, which starts tasks
        that become ready together in the order they were submitted, begins the long chains early."""
        readers: dict[str, set[str]] = {stage: set() for stage in self.upstream}
        for stage, ups in self.upstream.items():
            for up in ups:
                readers[up].add(stage)
        chain: dict[str, float] = {}

        def chain_of(stage: str) -> float:
            if stage not in chain:
                chain[stage] = self.minutes.get(stage, 1.0) + max(map(chain_of, readers[stage]), default=0.0)
            return chain[stage]

        waiting_on = {stage: len(ups) for stage, ups in self.upstream.items()}
        ready = [(-chain_of(stage), stage) for stage, count in waiting_on.items() if count == 0]
        heapq.heapify(ready)
        order = []
        while ready:
            _, stage = heapq.heappop(ready)
            order.append(stage)
            for reader in readers[stage]:
                waiting_on[reader] -= 1
                if waiting_on[reader] == 0:
                    heapq.heappush(ready, (-chain_of(reader), reader))
        return order

    def task(self, stage: str) -> "StageTask":
        reads = sorted(self.upstream[stage])
        pull = [up for up in reads if any(_depends_on(self.reads[stage], out) for out in self.cached[up])]
        return StageTask(stage, stage in self.stale, frozenset(self.reads[stage]),
                         {up: self.lock.get(up) for up in reads}, pull, int(self.resources[stage]["num_cpus"]))


@dataclasses.dataclass(frozen=True)
class StageTask:
    """What a worker is told of its stage, beside the results of the stages it reads."""

    address: str
    stale: bool  # not up to date in the workspace when the run started
    reads: frozenset[str]  # the paths it depends on
    before: dict[str, dict | None]  # the dvc.lock entries of the stages it reads, when the run started
    pull: list[str]  # the stages whose cached outputs it reads: pulled into its checkout
    threads: int = 1  # its CPUs: the OpenMP/torch threads its command gets (OMP_NUM_THREADS)


def plan(workspace: Path, targets: list[str], remote: dict, gpus_available: bool, machine_cpus: int) -> Plan:
    """DVC's graph of the targets and their upstream stages, and which of them are stale.

    machine_cpus: the CPUs of the engine's largest machine, what `meta: cpus: all` asks for; a
    stage never asks for more (Ray would wait for ever for a machine that has them).
    """
    import networkx as nx

    repo = _repo(workspace, remote)
    graph = repo.index.graph  # an edge runs from a stage to a stage it reads
    if targets:
        chosen = set()
        with _dvc_files_parsed_once():
            for target in targets:
                chosen.update(repo.stage.collect(target, with_deps=True))
    else:
        chosen = set(graph.nodes)
    chosen = {stage for stage in chosen if stage.cmd}  # not .dvc files: nothing to run
    upstream = {stage.addressing: {dep.addressing for dep in graph.successors(stage) if dep in chosen}
                for stage in chosen}
    reads = {stage.addressing: {str(dep.def_path) for dep in stage.deps} for stage in chosen}
    assert nx.is_directed_acyclic_graph(graph)
    # what `dvc status` does, on the stages collected above (repo.status would collect them again)
    with repo.lock:
        changed = {stage.addressing for stage in chosen if stage.status()}
    resources, minutes = {}, {}
    for stage in chosen:
        meta = stage.meta or {}
        resources[stage.addressing] = {"num_cpus": stage_cpus(stage.addressing, meta.get("cpus", 1), machine_cpus),
                                       "num_gpus": 1.0 if meta.get("gpu") and gpus_available else 0.0}
        minutes[stage.addressing] = float(meta.get("default_minutes", 1.0))
    lock = _lock_entries(workspace)
    cached = {stage.addressing: {str(out.def_path) for out in stage.outs if out.use_cache} for stage in chosen}
    return Plan(upstream, reads, changed, cached, resources, dict(lock), minutes)


def _lock_entries(workspace: Path) -> dict[str, dict]:
    """The workspace's dvc.lock entries, by stage ({} where it has none)."""
    from dvc.utils.serialize import load_yaml

    path = workspace / LOCK_FILE
    return (load_yaml(str(path)) or {}).get("stages", {}) if path.exists() else {}


def whole_machine_cpus(largest_machine: int, environ) -> int:
    """What `meta: cpus: all` asks for: the engine's largest machine's CPUs, at most the
    OMP_NUM_THREADS of the driver's environment where it sets one, as `dvc repro` run there
    would take it (cdpc.threads.available_cores)."""
    share = str(environ.get("OMP_NUM_THREADS", "")).strip()
    return max(1, min(largest_machine, int(share)) if share.isdigit() and int(share) > 0 else largest_machine)


def stage_cpus(address: str, declared, machine_cpus: int) -> int:
    """The CPUs a stage's task asks for: its `meta: cpus` (a count, or all), at most a machine's.

    The task's command gets as many OpenMP/torch threads (run_stage sets OMP_NUM_THREADS), so a
    stage that takes every core under `dvc repro` (cdpc.threads.available_cores) says `all`
    and gets the same.
    """
    if declared == "all":
        return machine_cpus
    if isinstance(declared, bool) or not isinstance(declared, int) or declared < 1:
        raise SystemExit(f"{address}: dvc.yaml meta cpus must be a whole number >= 1 or 'all', got {declared!r}")
    return min(declared, machine_cpus)


def push_up_to_date(workspace: Path, stages: list[str], remote: dict) -> None:
    """The cached outputs of the up-to-date stages, for the workers that read them."""
    repo = _repo(workspace, remote)
    if stages and Path(remote["url"]) != Path(repo.cache.local_cache_dir):  # the default: there already
        with _dvc_files_parsed_once():
            repo.push(targets=stages)


def receive(root: Path, results: list[dict], remote: dict) -> None:
    """Finished stages into the workspace: dvc.lock entries, cached and uncached outputs."""
    if not results:
        return
    repo = _repo(root, remote)
    with repo.lock:  # no DVC command of the user's edits dvc.lock meanwhile
        _merge_entries(root, results)
    _pull(repo, [result["address"] for result in results if result["cached"]])
    _unpack(root, results)
    _add_times(root, [result["times"] for result in results])


def _add_times(root: Path, logs: list[list[str]]) -> None:
    """The checkouts' stage-time logs (header, rows) appended to root's, as if the stages had run
    here; a row it has already (`collect` after `run`) is not added again."""
    path = root / TIMES_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    have, new = set(_lines(path)), []  # the header too: written once, by the first log
    for line in (line for log in logs for line in log):
        if line not in have:
            have.add(line)
            new.append(line)
    with path.open("a") as out:
        out.writelines(f"{line}\n" for line in new)


def _merge_entries(root: Path, results: list[dict]) -> None:
    """The stages' entries, as DVC wrote them where they ran, into root's dvc.lock.

    Read with DVC's plain YAML loader and written with its dumper: the same bytes as DVC's
    round-trip editing (which keeps comments a dvc.lock never has) in half the time: ~1.3 s for
    the smoke pipeline's 210 KB against 2.7, ~7 s for the default profile's 1 MB against 13.7.
    """
    from dvc.utils.serialize import dump_yaml, load_yaml

    path = root / LOCK_FILE
    lock = load_yaml(str(path)) if path.exists() else {}
    lock.setdefault("schema", "2.0")
    stages = lock.setdefault("stages", {})
    for result in results:
        stages[result["address"]] = result["entry"]
    partial = path.with_name(path.name + ".partial")
    dump_yaml(str(partial), lock)
    os.replace(partial, path)  # a runner killed meanwhile leaves the old dvc.lock, never half of one


def _pull(repo, stages: list[str]) -> None:
    """The stages' cached outputs from the remote."""
    if stages:
        with _dvc_files_parsed_once():
            repo.pull(targets=stages, force=True)


def _unpack(root: Path, results: list[dict]) -> None:
    """The finished stages' uncached outputs (figures, metrics), from their packs."""
    for result in results:
        for path in result["uncached"]:
            _remove(root / path)
        with tarfile.open(result["pack"]) as pack:
            pack.extractall(root, filter="data")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _depends_on(reads: set[str], path: str) -> bool:
    """Whether dependencies `reads` take in output `path`: it, a folder that holds it, or a file in it."""
    return any(path == dep or path.startswith(dep.rstrip("/") + "/") or dep.startswith(path.rstrip("/") + "/")
               for dep in reads)


def _outputs_changed(result: dict, before: dict | None, reads: set[str]) -> bool:
    """Whether the outputs of a rerun stage that a reader `reads` differ from dvc.lock's before the run."""
    def outs(entry):
        return sorted(json.dumps(out, sort_keys=True) for out in (entry or {}).get("outs", [])
                      if _depends_on(reads, out["path"]))
    return outs(result["entry"]) != outs(before)


# --- the worker's side ----------------------------------------------------------------------

def run_stage(settings: Settings, commit: str, stage: StageTask, env: dict, *upstream: dict | None) -> dict | None:
    """One stage in its checkout (a Ray task): the result `receive` takes, None if it need not run.

    Ray starts it once the tasks of the stages it reads have ended: `upstream` are their results
    (None for one that did not run). It runs if it was stale, or if outputs it reads changed.
    """
    address = stage.address
    inputs = [result for result in upstream if result is not None]
    if not stage.stale and not any(_outputs_changed(result, stage.before.get(result["address"]), stage.reads)
                                   for result in inputs):
        return None
    checkout = settings.checkout(address)
    _stop_earlier_attempt(checkout)
    if not (checkout / ".git").exists():
        _remove(checkout)
        checkout.parent.mkdir(parents=True, exist_ok=True)
        _git("clone", "-q", "--shared", "--no-checkout", str(settings.snapshots), str(checkout), cwd=checkout.parent)
    # Forced: the tracked files become the snapshot's; ignored ones (data/, .cdpc/: the stage's
    # partial outputs and checkpoints from an attempt that died) stay for the stage to resume from.
    _git("checkout", "-q", "--force", "--detach", commit, cwd=checkout)
    job = checkout / ".cdpc" / "distributed-job.json"
    job.parent.mkdir(parents=True, exist_ok=True)
    result_file = settings.result(commit, address)
    job.write_text(json.dumps({"address": address, "lock": _checkout_lock(stage, inputs), "inputs": inputs,
                               "pull": stage.pull, "remote": settings.remote,
                               "pack": str(settings.pack(address)), "result": str(result_file)}))
    log = settings.log(address)
    log.parent.mkdir(parents=True, exist_ok=True)
    settings.started(commit, address).write_text(socket.gethostname())  # the live view: running, not queued
    started = time.time()
    with open(log, "a") as out:
        out.write(f"=== {address} on {socket.gethostname()} at {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        out.flush()
        process = subprocess.Popen([sys.executable, "-m", "cdpc.distributed", "_stage", str(job)], cwd=checkout,
                                   env=_stage_env(env, stage.threads), stdout=out, stderr=subprocess.STDOUT,
                                   start_new_session=True, preexec_fn=_terminate_with_parent)
        (checkout / ".cdpc" / "distributed-attempt.json").write_text(
            json.dumps({"host": socket.gethostname(), "pgid": process.pid}))
        code = process.wait()
    if code < 0:
        raise StageKilled(f"{address}: killed by {signal.Signals(-code).name}; log: {log}")
    if code != 0:
        raise StageFailed(f"{address} failed; log: {log}: {_last_line(log)}")
    result = json.loads(result_file.read_text())
    result["seconds"] = time.time() - started
    shutil.rmtree(checkout)  # everything is in the remote and the pack now
    return result


def _stage_env(env: dict, threads: int) -> dict:
    """The stage command's environment: the worker's, the driver's `env`, and its threads said
    outright (Ray sets OMP_NUM_THREADS only where the worker's environment has none)."""
    return {**os.environ, **env, "OMP_NUM_THREADS": str(threads)}


def _terminate_with_parent() -> None:
    """In the child, before exec: a SIGTERM when the worker dies, even by SIGKILL (Linux)."""
    import ctypes

    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _stop_earlier_attempt(checkout: Path, patience_s: float = 60.0) -> None:
    """Wait for a dead worker's stage to finish stopping (it puts its outputs away), else kill it."""
    attempt = checkout / ".cdpc" / "distributed-attempt.json"
    if not attempt.exists():
        return
    earlier = json.loads(attempt.read_text())
    if earlier["host"] != socket.gethostname():
        return  # another machine's process: gone with its worker
    with contextlib.suppress(ProcessLookupError):
        os.killpg(earlier["pgid"], signal.SIGTERM)  # had the worker's death not sent it already
        deadline = time.time() + patience_s
        while time.time() < deadline:
            os.killpg(earlier["pgid"], 0)  # still there?
            time.sleep(0.5)
        os.killpg(earlier["pgid"], signal.SIGKILL)
    attempt.unlink()


def _checkout_lock(stage: StageTask, inputs: list[dict]) -> dict:
    """The dvc.lock a stage's checkout starts with: the entries of the stages it pulls, no more.

    DVC needs them only to pull those stages' outputs (the others' reach the checkout in git or
    in packs), and it parses and round-trips the whole file for each target it collects and when
    it records the stage (`_stage_in_checkout` empties it before that).
    """
    entries = {up: entry for up, entry in stage.before.items() if entry}  # as in the workspace
    entries.update({result["address"]: result["entry"] for result in inputs})  # rerun in this run
    return {"schema": "2.0", "stages": {up: entries[up] for up in stage.pull if up in entries}}


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


def _last_line(log: Path) -> str:
    lines = [line for line in log.read_text(errors="replace").splitlines() if line.strip()]
    return lines[-1].strip() if lines else "(empty log)"


def _stage_in_checkout(job_file: Path) -> None:
    """The worker's subprocess, in the checkout: inputs in, `dvc repro -s`, outputs out (one DVC index)."""
    from dvc.utils.serialize import dump_yaml, load_yaml

    job = json.loads(job_file.read_text())
    root, address, clock = Path.cwd(), job["address"], time.time()

    def stop(signum, frame):  # the worker died: stop the stage so that it puts its outputs away
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        os.killpg(0, signal.SIGTERM)
        raise SystemExit(128 + signum)

    def took(what: str) -> None:
        nonlocal clock
        print(f"[cdpc.distributed] {address}: {what} in {time.time() - clock:.1f} s", flush=True)
        clock = time.time()

    signal.signal(signal.SIGTERM, stop)
    dump_yaml(str(root / LOCK_FILE), job["lock"])  # before DVC reads it
    repo = _repo(root, job["remote"])
    _pull(repo, job["pull"])  # of every stage it reads: the snapshot's dvc.lock has those that did not rerun
    _unpack(root, job["inputs"])  # the snapshot's git files have those of the others
    # DVC round-trips the whole dvc.lock to record the stage (~0.3 ms a YAML node: ~1 s for a smoke
    # stage that pulls two others, far more for one that reads a hundred): with none left, it writes
    # the stage's entry alone. Without an entry of its own the stage always runs, as it should here.
    dump_yaml(str(root / LOCK_FILE), {"schema": "2.0", "stages": {}})
    took("inputs")
    (done,) = repo.reproduce(targets=[address], single_item=True)
    took("dvc repro")
    repo.push(targets=[address])
    uncached = sorted(str(out.def_path) for out in done.outs if not out.use_cache)
    pack = Path(job["pack"])
    pack.parent.mkdir(parents=True, exist_ok=True)
    partial = pack.with_name(pack.name + ".partial")
    with tarfile.open(partial, "w") as tar:
        for path in uncached:
            if (root / path).exists():
                tar.add(root / path, arcname=path)
    os.replace(partial, pack)
    entry = load_yaml(str(root / LOCK_FILE))["stages"][address]
    result = Path(job["result"])
    result.parent.mkdir(parents=True, exist_ok=True)
    result.with_suffix(".partial").write_text(json.dumps(
        {"address": address, "entry": entry, "cached": any(out.use_cache for out in done.outs),
         "uncached": uncached, "pack": str(pack),
         "times": _lines(root / TIMES_FILE)}))  # every attempt's, a killed one's too
    os.replace(result.with_suffix(".partial"), result)
    took("push and pack")


# --- the driver -----------------------------------------------------------------------------

def _worker_env() -> dict:
    """What a stage's command needs from the driver's environment (the venv's `python` first)."""
    keep = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "CDPC_STAGE")
    env = {name: os.environ[name] for name in keep if name in os.environ}
    env["PATH"] = f"{os.path.dirname(sys.executable)}{os.pathsep}{os.environ.get('PATH', '')}"
    return env


@contextlib.contextmanager
def _only_runner(workspace: Path):
    """Refuse a second runner on the same workspace: both would merge into its dvc.lock."""
    import fcntl

    path = workspace / ".dvc" / "tmp" / "cdpc-distributed.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            raise SystemExit(f"another cdpc.distributed run is collecting into {workspace} "
                             f"({lock.read().strip() or 'pid unknown'}); wait for it, or stop it first") from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"pid {os.getpid()} on {socket.gethostname()}")
        lock.flush()
        yield


def run(workspace: Path, targets: list[str], settings: Settings, address: str | None, workers: int | None) -> int:
    """Every stale stage of the targets, on the engine; collected into the workspace as they end."""
    import ray
    from tqdm import tqdm

    # What an earlier run finished but had not collected when its head stopped (the live view's
    # "done" in its last half minute): collected before anything is planned, so it does not rerun.
    earlier, left_over, _ = _left_over(workspace, settings)
    if left_over:
        receive(workspace, left_over, settings.remote)
        print(f"collected {len(left_over)} finished stages that run {earlier[:10]} had not")
    if address:
        ray.init(address=address, logging_level="warning", log_to_driver=False)
    else:
        # "local": an engine of its own, even where a cluster runs on this machine (ray.init joins that).
        ray.init(address="local", num_cpus=workers or os.cpu_count(), include_dashboard=False,
                 logging_level="warning", log_to_driver=False)
    try:
        gpus = ray.cluster_resources().get("GPU", 0) > 0
        largest = max(int(node["Resources"].get("CPU", 0)) for node in ray.nodes() if node["Alive"])
        the_plan = plan(workspace, targets, settings.remote, gpus, whole_machine_cpus(largest, os.environ))
        commit = snapshot(workspace, settings)
        (settings.work_dir / "runs" / commit).mkdir(parents=True, exist_ok=True)
        (settings.work_dir / "runs" / "latest").write_text(commit)
        push_up_to_date(workspace, sorted(stage for stage, outs in the_plan.cached.items()
                                      if outs and stage not in the_plan.stale), settings.remote)
        return _drive(ray, tqdm, workspace, the_plan, settings, commit)
    finally:
        ray.shutdown()


def _drive(ray, tqdm, workspace: Path, the_plan: Plan, settings: Settings, commit: str) -> int:
    """Every stage submitted at once, each with the tasks of the stages it reads as arguments, so
    that Ray starts it when they have ended (and fails it, unstarted, when one failed); the
    finished stages collected into the workspace every COLLECT_EVERY_S and at the end."""
    task = ray.remote(max_retries=RETRIES, retry_exceptions=[StageKilled])(run_stage)
    env, order = _worker_env(), the_plan.order()
    refs = {}  # stage -> its task; None for one that is up to date and reads no stage that may rerun
    for stage in order:
        reads = sorted(the_plan.upstream[stage])
        if stage not in the_plan.stale and all(refs[up] is None for up in reads):
            refs[stage] = None
            continue
        refs[stage] = task.options(name=stage, **the_plan.resources[stage]).remote(
            settings, commit, the_plan.task(stage), env, *(refs[up] for up in reads))
    pending = {ref: stage for stage, ref in refs.items() if ref is not None}
    finished: dict[str, dict | None] = {stage: None for stage, ref in refs.items() if ref is None}  # None: not run
    failed: dict[str, str] = {}
    uncollected, collected_at = [], time.time()
    # A terminal gets a live line; a log file one every half minute.
    bar = tqdm(total=len(order), initial=len(finished), desc="stages", unit="stage", dynamic_ncols=True,
               mininterval=0.5 if sys.stderr.isatty() else 30)
    while pending:
        done, rest = ray.wait(list(pending), num_returns=1, timeout=2.0)
        if rest and done:
            done += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
        ran = []
        for ref in sorted(done, key=lambda ref: order.index(pending[ref])):  # a failed stage before its readers
            stage = pending.pop(ref)
            try:
                result = ray.get(ref)
            except Exception as error:  # its StageFailed, a worker lost for good, or that of a stage it reads
                if the_plan.upstream[stage] & set(failed):
                    failed[stage] = "not started: a stage it reads failed"
                else:
                    failed[stage] = str(getattr(error, "cause", None) or error).strip().splitlines()[-1]
                    tqdm.write(f"FAILED stage '{stage}' after {_elapsed(settings, commit, stage):.0f} s: {failed[stage]}")
            else:
                finished[stage] = result
                if result is not None:
                    ran.append(result)
                    tqdm.write(f"Ran stage '{stage}' in {result['seconds']:.0f} s")
            bar.update()
        uncollected += ran
        if uncollected and (not pending or time.time() - collected_at >= COLLECT_EVERY_S):
            receive(workspace, uncollected, settings.remote)
            uncollected, collected_at = [], time.time()
        bar.set_postfix_str(_live_view(the_plan, set(pending.values()), set(finished), failed, settings, commit),
                            refresh=sys.stderr.isatty())  # a log file: at the bar's own pace
    bar.close()
    ran = [stage for stage, result in finished.items() if result is not None]
    print(f"{len(ran)} stages ran, {len(finished) - len(ran)} were up to date, {len(failed)} failed "
          f"or not started; logs in {settings.work_dir / 'logs'}")
    for stage, why in sorted(failed.items()):
        print(f"  failed: {stage}: {why}")
    return 1 if failed else 0


def _live_view(the_plan: Plan, pending: set[str], finished: set[str], failed: dict, settings: Settings,
               commit: str) -> str:
    """'2 waiting, 1 queued, 0 failed | running: a 12s, b 40s' (the bar counts those done): waiting
    for stages it reads, queued for a free CPU, running since its task began."""
    running, queued, waiting = [], 0, 0
    for stage in sorted(pending):
        if settings.started(commit, stage).exists():
            running.append(f"{stage} {_elapsed(settings, commit, stage):.0f}s")
        elif the_plan.upstream[stage] <= finished:
            queued += 1
        else:
            waiting += 1
    return f"{waiting} waiting, {queued} queued, {len(failed)} failed | running: {', '.join(running) or '-'}"


def _elapsed(settings: Settings, commit: str, stage: str) -> float:
    """Seconds since the stage's task began (its marker), 0 if it never began."""
    marker = settings.started(commit, stage)
    return time.time() - marker.stat().st_mtime if marker.exists() else 0.0


def collect(workspace: Path, settings: Settings) -> int:
    """The latest run's finished stages into the workspace (what `run` does as they finish),
    but for those it has already: their dvc.lock entry is the run's (`dvc checkout` restores
    their outputs if they were deleted since), or a newer one (see `_left_over`)."""
    commit, new, collected = _left_over(workspace, settings)
    if commit is None:
        raise SystemExit(f"no run to collect in {settings.work_dir}")
    receive(workspace, new, settings.remote)
    print(f"collected {len(new)} stages of run {commit[:10]} ({collected} were collected already)")
    return 0


def _left_over(workspace: Path, settings: Settings) -> tuple[str | None, list[dict], int]:
    """The latest run's commit, the results of its finished stages the workspace lacks, and how
    many it has: (None, [], 0) where no run has started.

    A stage's result is left out where the workspace's entry is the result's, and where it is
    neither the result's nor the one that run started from: the stage has run here since.
    """
    latest = settings.work_dir / "runs" / "latest"
    if not latest.exists():
        return None, [], 0
    commit = latest.read_text().strip()
    results = [json.loads(path.read_text()) for path in sorted((settings.work_dir / "runs" / commit).glob("*.json"))]
    here = _lock_entries(workspace) if results else {}
    missing = [result for result in results if here.get(result["address"]) != result["entry"]]
    then = _snapshot_lock_entries(settings, commit) if missing else {}  # the common case: none missing
    new = [result for result in missing if here.get(result["address"]) == then.get(result["address"])]
    return commit, new, len(results) - len(new)


def _snapshot_lock_entries(settings: Settings, commit: str) -> dict[str, dict]:
    """The dvc.lock entries of a run's snapshot: the workspace's when that run started."""
    from dvc.utils.serialize import parse_yaml

    shown = subprocess.run(["git", "show", f"{commit}:{LOCK_FILE}"], cwd=settings.snapshots, capture_output=True,
                           text=True)
    return (parse_yaml(shown.stdout, LOCK_FILE) or {}).get("stages", {}) if shown.returncode == 0 else {}


def _settings(workspace: Path, work_dir: str | None, remote: str | None) -> Settings:
    """--remote: a remote of the workspace's DVC config, or a URL or path.

    Default: the workspace's own DVC cache folder, which has a local remote's layout, so that on
    one machine the workspace's outputs are pushed and its collected ones pulled without a copy.
    """
    from dvc.repo import Repo

    work = Path(work_dir).resolve() if work_dir else workspace / DEFAULT_WORK_DIR
    if remote is None:
        config = {"url": Repo(str(workspace)).cache.local_cache_dir}
    elif "://" in remote or remote.startswith(("/", ".")):
        config = {"url": str(Path(remote).resolve()) if "://" not in remote else remote}
    else:
        remotes = Repo(str(workspace)).config["remote"]
        if remote not in remotes:
            raise SystemExit(f"--remote {remote!r}: no such DVC remote here; known: {', '.join(remotes) or 'none'}")
        config = dict(remotes[remote])
    return Settings(work, config)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cdpc.distributed", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    run_parser = commands.add_parser("run", help="run the stale stages of the targets on Ray and collect them")
    run_parser.add_argument("targets", nargs="*", help="dvc.yaml stages (as `dvc repro` takes them); default: all")
    engine = run_parser.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, default=None, help="a local engine of this many CPUs (default: all)")
    engine.add_argument("--address", default=None, help="join a running Ray cluster, e.g. auto or HOST:6379")
    collect_parser = commands.add_parser("collect", help="bring the latest run's finished stages into the workspace")
    for sub in (run_parser, collect_parser):
        sub.add_argument("--work-dir", default=None, help=f"shared by every worker (default: {DEFAULT_WORK_DIR})")
        sub.add_argument("--remote", default=None,
                         help="a DVC remote every worker reaches: its name here, a URL or a path "
                              "(default: this workspace's DVC cache folder, for workers on this machine)")
    stage_parser = commands.add_parser("_stage", help=argparse.SUPPRESS)
    stage_parser.add_argument("job")
    args = parser.parse_args(argv)
    if args.command == "_stage":
        _stage_in_checkout(Path(args.job))
        return 0
    workspace = Path.cwd()
    if args.command == "run" and args.workers is not None and args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    settings = _settings(workspace, args.work_dir, args.remote)
    with _only_runner(workspace):
        if args.command == "run":
            return run(workspace, args.targets, settings, args.address, args.workers)
        return collect(workspace, settings)


if __name__ == "__main__":
    sys.exit(main())
