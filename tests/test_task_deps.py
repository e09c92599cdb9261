"""Each task's stages depend on that task's files only (its experts, datasets and own runs).

Read off DVC itself, in a copy of the project that studies two tasks: every data dep of a
task's stage lies in data/tasks/<task> or data/cdpc/<task>, and what `dvc repro` would run
for one task's evaluation is that task's two experts and data, never the other task's.
"""

from __future__ import annotations

import pytest

from cdpc.envs.pairs import task_envs

TASKS = ["reacher-3joints", "halfcheetah-3legs"]


@pytest.fixture(scope="module")
def two_task_stages(tmp_path_factory):
    """{stage name: stage} of a project copy whose study has two tasks of different families."""
    from dvc.repo import Repo
    from dvc.scm import NoSCM

    from conftest import make_project_copy

    project = make_project_copy(tmp_path_factory.mktemp("two-tasks"), profile="smoke", overrides={
        "study": {"tasks": task_envs(TASKS)},
        "experts": {"source_steps": {"Reacher-obsreward-v0": 300, "HalfCheetah-obsreward-v0": 300},
                    "target_steps": {"Reacher-3joints-v0": 300, "HalfCheetah-3legs-v0": 300}}})
    repo = Repo(str(project), scm=NoSCM(str(project)), uninitialized=True)
    yield project, repo
    repo.close()


def _task_of(name: str) -> str | None:
    item = name.partition("@")[2]
    return next((task for task in TASKS if item == task or item.startswith(f"{task}-")), None)


def test_every_data_dep_of_a_task_stage_is_its_own(two_task_stages):
    project, repo = two_task_stages
    checked = 0
    for stage in repo.index.stages:
        task = _task_of(stage.name)
        if task is None or stage.name.startswith("task_inputs@"):
            continue
        for dep in stage.deps:
            path = str(dep.def_path)
            if path.startswith("data/"):
                assert path.startswith((f"data/tasks/{task}", f"data/cdpc/{task}/")), (stage.name, path)
                checked += 1
    assert checked > 20


def test_a_tasks_inputs_are_its_own_envs(two_task_stages):
    project, repo = two_task_stages
    (stage,) = repo.stage.collect(f"{project / 'dvc.yaml'}:task_inputs@halfcheetah-3legs")
    assert sorted(str(d.def_path) for d in stage.deps if str(d.def_path).startswith("data/")) == [
        "data/experts/HalfCheetah-3legs-v0/expert.zip", "data/experts/HalfCheetah-obsreward-v0/expert.zip",
        "data/source/HalfCheetah-obsreward-v0", "data/target/HalfCheetah-3legs-v0"]


def test_one_tasks_evaluation_runs_only_its_own_experts(two_task_stages):
    project, repo = two_task_stages
    upstream = {stage.name for stage in repo.stage.collect(f"{project / 'dvc.yaml'}:evaluate@reacher-3joints-0",
                                                           with_deps=True)}
    assert {"expert_source@Reacher-obsreward-v0", "expert_target@Reacher-3joints-v0"} <= upstream
    assert not any("HalfCheetah" in name or "halfcheetah" in name for name in upstream), sorted(upstream)
