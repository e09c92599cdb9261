"""Shared test helpers: the project root, params sections, a copy of the project to run stages in,
`dvc` in such a copy, and the smoke pipeline that one `dvc repro` builds for the whole session."""

from __future__ import annotations

import os

# Headless rendering, chosen before anything imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
# Under `pytest -n 2` each worker (and the stages it starts) keeps to one core, before torch
# is imported: two workers with two threads each would contend for the machine's two cores.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
# The library writes results where a pipeline stage would (cdpc.paths.output_root); the tests
# of interactive use (scratch/) take this out of their environment.
os.environ["CDPC_STAGE"] = "tests"

import dataclasses
import fcntl
import functools
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib
import pytest
import yaml

from cdpc import config

# Figures drawn in the tests' own process stay off-screen, whatever display the machine has.
# Not through MPLBACKEND: the notebooks' kernels inherit the environment, and ipykernel picks
# its inline backend only where MPLBACKEND is unset.
matplotlib.use("Agg")

ROOT = Path(__file__).resolve().parents[1]
PROJECT_FILES = ["dvc.yaml", "profiles", "notebooks", "cdpc", ".dvc/config", ".gitignore", ".dvcignore"]


def make_project_copy(dest: Path, profile: str = "smoke", overrides: dict | None = None) -> Path:
    """A runnable copy of the project in `dest`, its params.yaml = profile (+ overrides)."""
    for name in PROJECT_FILES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(src, dest / name)
    raw = config.load_raw(ROOT / "params.yaml", profile=profile)
    raw = config.merge(raw, overrides or {})
    (dest / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))
    return dest


@functools.lru_cache(maxsize=None)
def _params(profile: str | None) -> config.Params:
    return config.load(ROOT / "params.yaml", profile=profile)


def section(name: str, profile: str | None = None, **overrides):
    """A params section as the library takes it: params.yaml's (or a profile's), `overrides` replaced.

    name: a section ("decoder") or a subsection ("experts.sac"). The overrides are not
    validated: a test may give the library what params.yaml does not allow (labels without
    held-out pairs, say).
    """
    value = _params(profile)
    for part in name.split("."):
        value = getattr(value, part)
    return dataclasses.replace(value, **overrides)


@pytest.fixture
def raw():
    """params.yaml as a mapping, to plant bad values in."""
    return config.read_yaml(ROOT / "params.yaml")


def params_error(raw: dict) -> str:
    """The message of the ParamsError that parsing `raw` raises: one line."""
    with pytest.raises(config.ParamsError) as info:
        config.parse(raw)
    message = str(info.value)
    assert "\n" not in message  # one line
    return message


@pytest.fixture
def project_copy(tmp_path: Path):
    return lambda **kw: make_project_copy(tmp_path, **kw)


def dvc_process(project: Path, *args: str) -> subprocess.CompletedProcess:
    """`dvc ARGS` run in `project`; the stages' `python` is this environment's, as in an activated venv."""
    path = f"{os.path.dirname(sys.executable)}{os.pathsep}{os.environ['PATH']}"
    return subprocess.run([sys.executable, "-m", "dvc", *args], cwd=project, capture_output=True, text=True,
                          env={**os.environ, "PATH": path})


def dvc(project: Path, *args: str) -> str:
    """`dvc ARGS` in `project`, which must succeed: its stdout."""
    result = dvc_process(project, *args)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


@dataclasses.dataclass(frozen=True)
class SmokePipeline:
    """A git repository holding a project copy on the smoke profile, built by the parallel runner.

    Its Fig. 4 shows one pair (tests/test_morphologies.py renders one of each family).
    """

    root: Path
    repro_log: str  # the runner's output: which stages ran
    work_dir: Path  # the runner's: its DVC remote holds every stage's cached outputs

    def copy(self, dest: Path) -> Path:
        """A copy of its own to change (the build itself is shared: read it, never write to it).

        Not DVC's transient state (.dvc/tmp): a test's `dvc status` in the shared build writes
        its rwlock, which another worker's copy could catch half-written.
        """
        transient = self.root / ".dvc"
        shutil.copytree(self.root, dest, symlinks=True,
                        ignore=lambda folder, names: {"tmp"} if Path(folder) == transient else set())
        return dest


def git_init(project: Path) -> Path:
    """`project` as a git repository of one commit (DVC's pipelines live in one)."""
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t"}
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):
        subprocess.run(cmd, cwd=project, check=True, env=env)
    return project


def run_distributed(project: Path, *args: str) -> subprocess.CompletedProcess:
    """`python -m cdpc.distributed ARGS` in `project` (the stages' `python` is this environment's)."""
    path = f"{os.path.dirname(sys.executable)}{os.pathsep}{os.environ['PATH']}"
    return subprocess.run([sys.executable, "-m", "cdpc.distributed", *args], cwd=project, capture_output=True,
                          text=True, env={**os.environ, "PATH": path})


def _build_smoke_pipeline(project: Path, work_dir: Path) -> str:
    """The smoke pipeline as the README's `make repro` builds it: every stage on a local Ray engine
    of two workers, collected into `project` (the runner's own tests: tests/test_distributed.py)."""
    make_project_copy(project, profile="smoke")
    morphologies = project / "notebooks" / "morphologies.py"
    text = morphologies.read_text()
    assert 'pairs = "all"' in text, "the morphologies notebook's parameters cell changed: update this"
    morphologies.write_text(text.replace('pairs = "all"', 'pairs = ["reacher-3joints"]'))
    result = run_distributed(git_init(project), "run", "--workers", "2", "--work-dir", str(work_dir),
                             "--remote", str(work_dir / "remote"))  # a folder remote, as on a cluster
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    return result.stdout + result.stderr


@pytest.fixture(scope="session")
def smoke_pipeline(tmp_path_factory) -> SmokePipeline:
    """The whole smoke pipeline, run once by the parallel runner for every test of the session.

    Under pytest-xdist the workers share it: the first to ask builds it under a file lock, the
    other waits for it (the tests that read it are collected last, see LONG_TESTS). A failed
    build is recorded, so that the other worker fails at once instead of building again.
    """
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # parent: this session's, all workers'
    root, log, failure = shared / "smoke_pipeline", shared / "smoke_pipeline.log", shared / "smoke_pipeline.failed"
    work_dir = shared / "smoke_pipeline_runner"
    with open(shared / "smoke_pipeline.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if failure.exists():
            pytest.fail(f"the smoke pipeline failed to build (in another worker): {failure.read_text()[-2000:]}")
        if not log.exists():
            try:
                log_text = _build_smoke_pipeline(root, work_dir)
            except BaseException as err:
                failure.write_text(f"{type(err).__name__}: {err}")
                raise
            log.write_text(log_text)
    return SmokePipeline(root, log.read_text(), work_dir)


# The longest tests are collected first, in this order, and the tests that read the shared
# smoke pipeline last. `pytest -n 2 --maxschedchunk 1` (the Makefile's) hands each worker two
# tests to start with: the first worker builds the smoke pipeline (test_dvc_repro_is_incremental
# asks for it first; its second test is a short one) while the second runs the halfcheetah
# stages, the notebook in JupyterLab's browser and then the rest; the pipeline's readers come
# once it is built.
LONG_TESTS = ("test_dvc_repro_is_incremental", "test_halfcheetah_3legs_runs_every_cdpc_stage",
              "test_the_gridworld_notebook_runs_in_jupyterlab")


def pytest_collection_modifyitems(items: list) -> None:
    order = {name: rank for rank, name in enumerate(LONG_TESTS)}
    last = len(LONG_TESTS) + 1

    def rank(item) -> int:
        if item.name in order:
            return order[item.name]
        return last if "smoke_pipeline" in getattr(item, "fixturenames", ()) else len(LONG_TESTS)

    items.sort(key=rank)  # stable: the rest keep their order
    # the first worker's second test runs after the pipeline's build: a short one
    short = next((i for i, item in enumerate(items) if rank(item) == len(LONG_TESTS)), None)
    if items and items[0].name == LONG_TESTS[0] and short is not None:
        items.insert(1, items.pop(short))


def run_stages(project: Path, sequence) -> None:
    """Run (stage, item) pairs in order, as `dvc repro` would: task_inputs is no notebook stage."""
    from cdpc import stage
    from cdpc.study import TaskFiles, assemble_inputs

    for name, item in sequence:
        if name == "task_inputs":
            assemble_inputs(TaskFiles(project, item))
        else:
            stage.run(name, item, root=project)


def record_resets(monkeypatch, module) -> list:
    """Every `seed` passed to reset() by the envs `module` makes with make_env, in order."""
    import gymnasium as gym

    from cdpc.envs import make_env

    seeds: list = []

    class RecordResets(gym.Wrapper):
        def reset(self, *, seed=None, options=None):
            seeds.append(seed)
            return self.env.reset(seed=seed, options=options)

    monkeypatch.setattr(module, "make_env", lambda env_id, **kwargs: RecordResets(make_env(env_id, **kwargs)))
    return seeds
