"""Shared test helpers: the project root, params sections, and a copy of the project to run stages in."""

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
import functools
import shutil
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
PROJECT_FILES = ["dvc.yaml", "profiles", "notebooks", "cdpc", ".dvc/config"]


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


# The end-to-end pipeline runs take minutes each and the rest of the suite about as long, so
# they are collected first, in this order. `pytest -n 2 --maxschedchunk 1` (the Makefile's)
# hands each worker two tests to start with: the first worker runs the dvc repro (the
# longest) and the sweep, the second the halfcheetah stages and the firewall check; both then
# share the rest, the worked examples and the notebook in JupyterLab's browser (a few minutes) first.
LONG_TESTS = ("test_dvc_repro_is_incremental", "test_halfcheetah_3legs_runs_every_cdpc_stage",
              "test_a_sweep_runs_end_to_end_on_validation_episodes",
              "test_zeroed_rewards_change_no_output_of_a_reward_free_stage", "test_the_worked_examples_run",
              "test_the_gridworld_notebook_runs_in_jupyterlab")


def pytest_collection_modifyitems(items: list) -> None:
    order = {name: rank for rank, name in enumerate(LONG_TESTS)}
    items.sort(key=lambda item: order.get(item.name, len(LONG_TESTS)))  # stable: the rest keep their order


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
