"""The stage runner keeps outputs safe: bad params, failed and killed runs leave the last good ones.

The end-to-end cases run the gridworld stage in a copy of the shared smoke pipeline, with a cell
planted in the copy's notebook to make it fail or hang midway, once it has rewritten a figure
(and before the learning runs, which would take ~15 s more).
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cdpc import stage
from cdpc.stage import GuardedOutputs
from conftest import ROOT, dvc_process, git_init


def snapshot(root: Path, folders=("metrics", "figures", "data")) -> dict[str, str]:
    """Every file under `folders` with its SHA-256 (not the failed runs' notebooks, kept to read)."""
    files = {}
    for folder in folders:
        for path in sorted((root / folder).rglob("*")):
            if path.is_file() and not path.name.endswith(".partial.ipynb"):
                files[str(path.relative_to(root))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return files


PLANTED = "\n# %% planted\n"
FIRST_FIGURE = 'plots.show(fig, figures / "fig1_cii_example")\n'


def plant(project: Path, code: str) -> None:
    """A cell in the copy's gridworld notebook right after the cell that rewrites Fig. 1."""
    notebook = project / "notebooks" / "gridworld.py"
    text = notebook.read_text()
    assert text.count(FIRST_FIGURE) == 1, "the gridworld notebook no longer writes Fig. 1 so: update this"
    at = text.index("\n# %%", text.index(FIRST_FIGURE))  # the next cell's start
    notebook.write_text(text[:at] + PLANTED + code + "\n" + text[at:])


def unplant(project: Path, code: str) -> None:
    notebook = project / "notebooks" / "gridworld.py"
    notebook.write_text(notebook.read_text().replace(PLANTED + code + "\n", ""))


@pytest.fixture
def gridworld_done(smoke_pipeline, tmp_path):
    """A copy of its own of the smoke pipeline (whose gridworld stage has run): (project, its outputs' snapshot)."""
    project = smoke_pipeline.copy(tmp_path / "project")
    return project, snapshot(project)


def test_every_output_is_persist_so_dvc_never_deletes_one():
    """DVC deletes non-persist outputs before the command, i.e. before any validation."""
    import yaml

    for name, spec in yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"].items():
        body = spec.get("do", spec)
        for kind in ("outs", "metrics", "plots"):
            for out in body.get(kind, []):
                assert isinstance(out, dict), f"{name}: {out} is not persist"
                (options,) = out.values()
                assert options.get("persist") is True, f"{name}: {out} is not persist"


def test_a_failed_run_leaves_the_last_outputs(gridworld_done):
    project, before = gridworld_done
    plant(project, "raise RuntimeError('planted failure')")
    with pytest.raises(stage.StageError) as failure:
        stage.run("gridworld", root=project)
    message = str(failure.value)
    assert "\n" not in message and "RuntimeError: planted failure" in message and "cell" in message
    assert snapshot(project) == before  # the figures it rewrote are the old ones again
    assert not (project / ".cdpc" / "backup").exists() or not any((project / ".cdpc" / "backup").iterdir())


def test_a_bad_param_touches_nothing(gridworld_done):
    project, before = gridworld_done
    text = (project / "params.yaml").read_text()
    (project / "params.yaml").write_text(text.replace("lr: 0.05", "lr: .inf"))
    result = subprocess.run([sys.executable, "-m", "cdpc.stage", "gridworld"], cwd=project, capture_output=True,
                            text=True)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "gridworld.lr" in result.stderr
    assert snapshot(project) == before


def _wait_for(path: Path, timeout: float = 120.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and path.read_text().strip():
            return path.read_text().strip()
        time.sleep(0.2)
    raise AssertionError(f"{path} never appeared")


def _gone(pid: int, timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.2)
    return False


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_runner_takes_the_kernel_with_it(gridworld_done, how):
    """The kernel (in a session of its own) stops with the runner; the outputs come back."""
    project, before = gridworld_done
    marker = project / "kernel.pid"
    hang = f"import os, time\nopen({str(marker)!r}, 'w').write(str(os.getpid()))\ntime.sleep(600)"
    plant(project, hang)
    runner = subprocess.Popen([sys.executable, "-m", "cdpc.stage", "gridworld"], cwd=project,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    kernel = int(_wait_for(marker))
    runner.send_signal(how)
    _, stderr = runner.communicate(timeout=60)
    assert _gone(kernel), "the kernel outlived its runner"
    if how == signal.SIGTERM:  # rolled back at once, with one line
        assert runner.returncode == 2 and "stopped by SIGTERM" in stderr.strip().splitlines()[-1]
        assert snapshot(project) == before
    else:  # rolled back by the next run, before it starts
        assert (project / ".cdpc" / "backup" / "gridworld").is_dir()
        unplant(project, hang)
        outputs = GuardedOutputs(project, "gridworld", stage.stage_outputs(project, "gridworld"), resumable=False)
        outputs.begin()
        outputs.roll_back()  # begin restored the killed run's backup first; this leaves that state
        assert snapshot(project) == before


def test_guarded_outputs_keep_a_resumable_runs_progress(tmp_path):
    out, metric = tmp_path / "data" / "decoder", tmp_path / "metrics" / "decoder.json"
    out.mkdir(parents=True)
    metric.parent.mkdir()
    (out / "step_1.pt").write_text("good run")
    metric.write_text("good")
    outputs = GuardedOutputs(tmp_path, "decoder@x", [out, metric], resumable=True)

    outputs.begin()  # a resumable run starts from its last outputs
    assert (out / "step_1.pt").read_text() == "good run"
    (out / "step_2.pt").write_text("progress")
    (out / ".cdpc-tmp-step_3.pt.abcd1234").write_text("torn")  # a write the kill interrupted
    outputs.roll_back()  # the run failed: last good outputs back, its progress aside
    assert sorted(p.name for p in out.iterdir()) == ["step_1.pt"] and metric.read_text() == "good"

    outputs.begin()  # the next run goes on from the failed run's progress, without its torn file
    assert sorted(p.name for p in out.iterdir()) == ["step_1.pt", "step_2.pt"]
    (out / "step_3.pt").write_text("done")
    metric.write_text("new")
    outputs.commit()
    assert sorted(p.name for p in out.iterdir()) == ["step_1.pt", "step_2.pt", "step_3.pt"]
    assert not (tmp_path / ".cdpc" / "partial" / "decoder@x").exists()


def test_guarded_outputs_start_a_plain_stage_from_nothing(tmp_path):
    out = tmp_path / "figures" / "grid"
    out.mkdir(parents=True)
    (out / "stale.png").write_text("from an older run")
    outputs = GuardedOutputs(tmp_path, "grid", [out], resumable=False)
    outputs.begin()
    assert not out.exists()  # as DVC would give it: no stale file enters the new outputs
    out.mkdir()
    (out / "new.png").write_text("new")
    outputs.commit()
    assert sorted(p.name for p in out.iterdir()) == ["new.png"]


def test_plain_dvc_repro_with_a_bad_param_deletes_nothing(project_copy):
    """The issue's case: `data.expert_ratio: 1.5`, then `dvc repro data_target@…`, lost the dataset."""
    project = git_init(project_copy(profile="smoke"))
    outputs = stage.stage_outputs(project, "data_target@Reacher-3joints-v0")
    expert = project / "data" / "experts" / "Reacher-3joints-v0" / "expert.zip"
    # Stand-ins for the stage's input expert and for the outputs of its last good run.
    for path in [expert, *(p if p.suffix else p / "episodes" / "data" for p in outputs)]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("from the last good run")
    before = snapshot(project, folders=("data", "metrics"))
    text = (project / "params.yaml").read_text()
    (project / "params.yaml").write_text(text.replace("expert_ratio: 0.2", "expert_ratio: 1.5", 1))
    result = dvc_process(project, "repro", "--single-item", "data_target@Reacher-3joints-v0")
    assert result.returncode != 0
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "data.expert_ratio = 1.5" in errors[0], result.stderr
    assert snapshot(project, folders=("data", "metrics")) == before


def test_a_profile_round_trip_republishes_the_expert(smoke_pipeline, tmp_path):
    """smoke -> other SAC settings -> smoke: the last run publishes smoke's finished expert again."""
    import yaml

    project = smoke_pipeline.copy(tmp_path / "project")
    expert_stage = ("expert_target", "Reacher-3joints-v0")
    # Trained here on the smoke profile: the parallel runner that built the copy trained it in a
    # checkout of its own, whose store of finished runs went with the checkout.
    stage.run(*expert_stage, root=project)
    smoke = snapshot(project, folders=("data/experts", "metrics/experts"))
    params = yaml.safe_load((project / "params.yaml").read_text())
    original = (project / "params.yaml").read_text()
    params["experts"]["sac"]["batch_size"] = 64
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    stage.run(*expert_stage, root=project)
    assert snapshot(project, folders=("data/experts", "metrics/experts")) != smoke
    (project / "params.yaml").write_text(original)
    executed = stage.run(*expert_stage, root=project)
    assert snapshot(project, folders=("data/experts", "metrics/experts")) == smoke
    assert "resumed_from_step=300" in executed.read_text()  # published from its finished run: no training
    assert len(list((project / ".cdpc" / "experts" / "Reacher-3joints-v0").iterdir())) == 2


def test_a_notebook_run_by_hand_names_the_target_that_makes_its_missing_input(project_copy, monkeypatch):
    project = project_copy(profile="smoke")
    monkeypatch.delenv("CDPC_STAGE")
    with pytest.raises(stage.MissingInputError) as missing:
        stage.check_inputs("decoder", "reacher-3joints/0/cdpc", root=project)
    message = str(missing.value)
    assert "\n" not in message and message.startswith("missing input data/tasks/reacher-3joints: ")
    assert "`dvc repro task_inputs@reacher-3joints` makes it" in message and "min on the default profile" in message
    assert "make smoke" in message
    with pytest.raises(stage.StageError, match="no stage 'decoder@reacher-9joints-0-cdpc'"):
        stage.check_inputs("decoder", "reacher-9joints/0/cdpc", root=project)
    monkeypatch.setenv("CDPC_STAGE", "decoder@reacher-3joints-0-cdpc")  # a stage: DVC made its deps
    assert stage.check_inputs("decoder", "reacher-3joints/0/cdpc", root=project) is None


def test_every_pipeline_notebook_checks_its_inputs_first():
    import jupytext

    for name, spec in stage.STAGES.items():
        cells = [cell for cell in jupytext.read(ROOT / spec.notebook).cells if cell.cell_type == "code"]
        first = cells[1].source  # the cell after `parameters`
        if name in ("gridworld", "expert_source", "expert_target"):  # no inputs of another stage
            assert "check_inputs" not in first
        else:
            assert first.startswith("from cdpc.stage import check_inputs") and "check_inputs(" in first, name
