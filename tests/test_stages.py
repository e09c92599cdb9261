"""The gridworld notebook as a pipeline stage: papermill on the smoke profile, and dvc repro."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jupytext
import pytest

from cdpc import config, stage
from conftest import ROOT

METRIC_TYPES = {
    "zero_dcc_loss_decoders": int,
    "preference_consistent_among_zero_loss": int,
    "recovery_rate_dcc": float,
    "recovery_rate_cdpc": float,
}


CORE_STAGES = ("gridworld", "expert_source@Reacher-obsreward-v0", "expert_target@Reacher-3joints-v0",
               "data_target@Reacher-3joints-v0", "data_source@Reacher-obsreward-v0", "task_inputs@reacher-3joints")
CDPC_STAGES = ("models@reacher-3joints-0", "decoder@reacher-3joints-0-cdpc", "decoder@reacher-3joints-0-no_pref",
               "evaluate@reacher-3joints-0", "baselines@reacher-3joints-0", "sac_off_tr@reacher-3joints-0",
               "dcc@reacher-3joints-0", "cmd@reacher-3joints-0", "cat_tr@reacher-3joints-0",
               "naive_cdpc@reacher-3joints-0", "cdpc_figures@reacher-3joints")
# the smoke profile's sweeps: their conditions, then their figures
SWEEP_STAGES = ("sweep_planner_noise@reacher-3joints-0-0.0", "sweep_planner_noise@reacher-3joints-0-0.1",
                "sweep_planner_init_std@reacher-3joints-0-0.1")
SWEEP_FIGURES = ("sweep_figures@planner_noise", "sweep_figures@planner_init_std")
# the stages that read the planner's params (mpc): CDPC's evaluation, every baseline with a
# state decoder and the sweeps' conditions (the figures read only their outputs)
PLANNER_STAGES = ("evaluate@reacher-3joints-0", "dcc@reacher-3joints-0", "cmd@reacher-3joints-0",
                  "cat_tr@reacher-3joints-0", *SWEEP_STAGES)


def _parameters_cell(notebook: str) -> dict:
    nb = jupytext.read(ROOT / notebook)
    cells = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
    assert len(cells) == 1, f"{notebook} needs exactly one cell tagged 'parameters'"
    values: dict = {}
    exec(cells[0].source, {}, values)
    return values


def _default_item(cell: dict) -> str | None:
    """The stage item a parameters cell stands for: an env, a task, task/seed[/variant], a sweep or its condition."""
    if "sweep" in cell:
        return f"{cell['sweep']}/{cell['task']}/{cell['seed']}/{cell['value']}" if "value" in cell else cell["sweep"]
    if "env" in cell:
        return cell["env"]
    if "variant" in cell:
        return f"{cell['task']}/{cell['seed']}/{cell['variant']}"
    if isinstance(cell.get("seed"), int) and "task" in cell:
        return f"{cell['task']}/{cell['seed']}"
    return cell.get("task")


@pytest.mark.parametrize("notebook", sorted({spec.notebook for spec in stage.STAGES.values()}))
def test_notebook_defaults_match_params_yaml(notebook):
    """The parameters cell (what JupyterLab runs) holds the default profile's values."""
    cell = _parameters_cell(notebook)
    params = config.load(ROOT / "params.yaml")
    item = _default_item(cell)
    # A notebook shared by foreach stages defaults to one item of one of them.
    candidates = [
        spec for spec in stage.STAGES.values()
        if spec.notebook == notebook and (spec.items is None or item in spec.items(params))
    ]
    assert candidates, f"{notebook}: its default item {item!r} is no item of its stages"
    spec = candidates[0]
    expected = spec.parameters(params, item if spec.items else None)
    differ = {key: (cell.get(key), expected.get(key)) for key in cell.keys() | expected.keys()
              if cell.get(key) != expected.get(key)}
    assert not differ, (f"{notebook}: the parameters cell differs from params.yaml (notebook, params.yaml): "
                        f"{differ}; `git checkout {notebook}` undoes a saved edit (README, Notebooks)")


def test_gridworld_notebook_runs_on_smoke_profile(project_copy):
    project = project_copy(profile="smoke")
    executed = stage.run("gridworld", root=project)
    assert executed == project / "data" / "notebooks" / "gridworld.ipynb"
    metrics = json.loads((project / "metrics" / "gridworld.json").read_text())
    for key, kind in METRIC_TYPES.items():
        assert isinstance(metrics[key], kind), key
    assert metrics["zero_dcc_loss_decoders"] == 2
    assert metrics["preference_consistent_among_zero_loss"] == 1
    assert metrics["recovery_rate_cdpc"] > metrics["recovery_rate_dcc"]
    for fig in ("fig1_cii_example", "dcc_enumeration", "learned_recovery"):
        for suffix in (".png", ".pdf"):
            assert (project / "figures" / "gridworld" / f"{fig}{suffix}").stat().st_size > 1000
    assert not list((project / "data" / "notebooks").glob(".*partial*"))


def _dvc(project, *args) -> str:
    # The stage commands call `python`: the one of this environment, as in an activated venv.
    path = f"{os.path.dirname(sys.executable)}{os.pathsep}{os.environ['PATH']}"
    result = subprocess.run([sys.executable, "-m", "dvc", *args], cwd=project, capture_output=True, text=True,
                            env={**os.environ, "PATH": path})
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def _stale_stages(project) -> set[str]:
    """The stages `dvc status` says a repro would run (each is a line `name:` at column 0)."""
    lines = _dvc(project, "status").splitlines()
    return {line[:-1] for line in lines if line.endswith(":") and not line[0].isspace()}


def test_dvc_repro_is_incremental(project_copy):
    """repro runs every stage; a second repro does nothing; a param reruns only its readers."""
    tiny = {"gridworld": {"n_inits": 2, "steps": 20}}
    project = project_copy(profile="smoke", overrides=tiny)
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    for cmd in (["git", "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):
        subprocess.run(cmd, cwd=project, check=True, env=env)
    first = _dvc(project, "repro")
    for name in (*CORE_STAGES, *CDPC_STAGES, *SWEEP_STAGES, *SWEEP_FIGURES, "claims"):
        assert f"Running stage '{name}'" in first, name
    for fig in ("fig6_decoder_performance", "fig6_decoder_performance_all", "fig7_without_preferences",
                "fig8_preference_accuracy", "fig8_preference_accuracy_all", "fig12_naive_cdpc", "planners"):
        assert (project / "figures" / "cdpc" / "reacher-3joints" / f"{fig}.png").stat().st_size > 1000, fig
    summary = json.loads((project / "metrics" / "cdpc_summary" / "reacher-3joints.json").read_text())
    assert set(summary["methods"]) == {"cdpc", "cdpc_no_pref", "untrained_decoder", "bc", "expert", "random",
                                       "zero_action", "cdpc_cem", "cdpc_mppi", "bc_top_10", "bc_top_20", "bc_top_50",
                                       "sac_off_tr", "sac_off_rm", "dcc", "mpc_dcc", "cmd", "mpc_cmd", "cat_tr",
                                       "mpc_cat_tr", "naive_cdpc"}
    assert set(summary["preference_accuracy"]) == {"cdpc", "cdpc_no_pref", "untrained_decoder", "dcc", "cmd", "cat_tr"}
    assert summary["target_interactions"]["cat_tr"] >= 128  # the smoke budget, plus the normaliser's steps
    assert set(summary["targets"]) == {"cdpc_above_bc", "cdpc_above_cdpc_no_pref", "cdpc_above_untrained_decoder",
                                       "cdpc_normalized_score_at_least_0.9"}
    second = _dvc(project, "repro")
    assert "Running stage" not in second and "up to date" in second
    text = (project / "params.yaml").read_text()
    # A comment reruns nothing...
    (project / "params.yaml").write_text(text + "# a note\n")
    assert "Running stage" not in _dvc(project, "repro")
    # ...a planner param makes the stages that plan stale, and only those: read off `dvc status`
    # (rerunning them takes minutes; what reads their outputs follows, as the next step shows)...
    (project / "params.yaml").write_text(text.replace("samples: 8", "samples: 9"))
    assert _stale_stages(project) == set(PLANNER_STAGES)
    # ...a gridworld param reruns the gridworld, then the claims table that reads its metrics...
    text = text.replace("n_inits: 2\n", "n_inits: 3\n")
    (project / "params.yaml").write_text(text)
    rerun = _dvc(project, "repro")
    assert "Running stage 'gridworld'" in rerun and "Running stage 'claims'" in rerun
    assert rerun.count("Running stage") == 2
    # ...and a teacher param reruns the target data and what learns from it, never the experts.
    # The data stage runs for real; what learns from it is read off `dvc status` instead of
    # rerun (its 11 stages would take minutes).
    (project / "params.yaml").write_text(text.replace("flip_ratio: 0.0", "flip_ratio: 0.1"))
    assert _stale_stages(project) == {"data_target@Reacher-3joints-v0"}
    _dvc(project, "repro", "data_target@Reacher-3joints-v0")
    # the task's copy of its inputs is next; what learns from it follows once it has run
    assert _stale_stages(project) == {"task_inputs@reacher-3joints"}
    _dvc(project, "repro", "task_inputs@reacher-3joints")
    # the figures read only those stages' outputs: they rerun after them
    assert _stale_stages(project) == (set(CDPC_STAGES) - {"cdpc_figures@reacher-3joints"}) | set(SWEEP_STAGES)
    assert "zero_dcc_loss_decoders" in _dvc(project, "metrics", "show")
    assert "preferences.flip_ratio" in _dvc(project, "params", "diff")


def test_stage_rejects_unknown_items(project_copy):
    project = project_copy(profile="smoke")
    with pytest.raises(stage.StageError, match="one of: Reacher-3joints-v0"):
        stage.run("expert_target", "Reacher-4joints-v0", root=project)
    with pytest.raises(stage.StageError, match="takes no item"):
        stage.run("gridworld", "x", root=project)
