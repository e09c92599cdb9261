"""The gridworld notebook as a pipeline stage: papermill on the smoke profile, and dvc repro."""

from __future__ import annotations

import json

import jupytext
import pandas as pd
import pytest

from cdpc import config, stage
from conftest import ROOT, dvc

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
# Table 3's conditions, the candidate ranking and App. E's episode: they plan too
PLANNING_ANALYSES = ("model_noise@reacher-3joints-0-0.0", "model_noise@reacher-3joints-0-0.1",
                     "candidate_ranking@reacher-3joints-0", "episode_video@reacher-3joints")
ANALYSIS_FIGURES = ("model_noise_table", "candidate_ranking_figure@reacher-3joints")
# the smoke profile's data sweeps: one value each, every stage of the sweep on its own D_tar
DATA_SWEEP_DATA = ("target_size_data_target@target_size-4000-reacher-3joints",
                   "expert_share_data_target@expert_share-0.5-reacher-3joints",
                   "label_flips_data_target@label_flips-0.2-reacher-3joints")
DATA_SWEEP_STAGES = (*DATA_SWEEP_DATA,
                     *(f"{sweep}_{kind}@{sweep}-{value}-reacher-3joints-0{'-cdpc' if kind == 'decoder' else ''}"
                       for sweep, value, kinds in (("target_size", 4000, ("models", "decoder", "evaluate", "baselines",
                                                                          "sac_off_tr", "dcc", "cmd")),
                                                   ("expert_share", 0.5, ("models", "decoder", "evaluate")),
                                                   ("label_flips", 0.2, ("models", "decoder", "evaluate")))
                       for kind in kinds))
DATA_SWEEP_FIGURES = tuple(f"data_sweep_figure@{sweep}" for sweep in ("target_size", "expert_share", "label_flips"))
# the stages that read the planner's params (mpc): CDPC's evaluation, every baseline with a
# state decoder, the sweeps' conditions and the analyses that plan (the figures read only their outputs)
PLANNER_STAGES = ("evaluate@reacher-3joints-0", "dcc@reacher-3joints-0", "cmd@reacher-3joints-0",
                  "cat_tr@reacher-3joints-0", *SWEEP_STAGES, *PLANNING_ANALYSES,
                  *(name for name in DATA_SWEEP_STAGES if name.split("@")[0].endswith(("_evaluate", "_dcc", "_cmd"))))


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


def test_gridworld_notebook_runs_on_smoke_profile(smoke_pipeline):
    project = smoke_pipeline.root  # its gridworld stage ran on the smoke profile
    assert (project / "data" / "notebooks" / "gridworld.ipynb").is_file()
    metrics = json.loads((project / "metrics" / "gridworld.json").read_text())
    for key, kind in METRIC_TYPES.items():
        assert isinstance(metrics[key], kind), key
    assert metrics["zero_dcc_loss_decoders"] == 2
    assert metrics["preference_consistent_among_zero_loss"] == 1
    assert metrics["recovery_rate_cdpc"] > metrics["recovery_rate_dcc"]
    # every learner reaches a zero-DCC-loss decoder; with preferences all 20 find the truth, without
    # them some find its transpose (DCC alone cannot tell the two apart)
    runs = pd.read_csv(project / "metrics" / "gridworld_runs.csv")
    assert len(runs) == 40 and runs.final_dcc_loss.max() < 1e-2
    outcomes = runs.groupby("method").outcome.value_counts().unstack(fill_value=0)
    assert outcomes.loc["CDPC", "true correspondence"] == 20
    assert 0 < outcomes.loc["DCC", "CII twin (transpose)"] < 20
    for fig in ("fig1_cii_example", "dcc_enumeration", "learned_recovery"):
        for suffix in (".png", ".pdf"):
            assert (project / "figures" / "gridworld" / f"{fig}{suffix}").stat().st_size > 1000
    assert not list((project / "data" / "notebooks").glob(".*partial*"))


def _stale_stages(project) -> set[str]:
    """The stages `dvc status` says a repro would run (each is a line `name:` at column 0)."""
    lines = dvc(project, "status").splitlines()
    return {line[:-1] for line in lines if line.endswith(":") and not line[0].isspace()}


def test_dvc_repro_is_incremental(smoke_pipeline, tmp_path):
    """repro runs every stage; a second repro does nothing; a param makes only its readers stale."""
    first = smoke_pipeline.repro_log
    for name in (*CORE_STAGES, *CDPC_STAGES, *SWEEP_STAGES, *SWEEP_FIGURES, *PLANNING_ANALYSES, *ANALYSIS_FIGURES,
                 *DATA_SWEEP_STAGES, *DATA_SWEEP_FIGURES, "claims", "morphologies"):
        assert f"Ran stage '{name}'" in first, name
    built = smoke_pipeline.root
    for fig in ("fig6_decoder_performance", "fig6_decoder_performance_all", "fig7_without_preferences",
                "fig8_preference_accuracy", "fig8_preference_accuracy_all", "fig12_naive_cdpc", "planners"):
        assert (built / "figures" / "cdpc" / "reacher-3joints" / f"{fig}.png").stat().st_size > 1000, fig
    summary = json.loads((built / "metrics" / "cdpc_summary" / "reacher-3joints.json").read_text())
    assert set(summary["methods"]) == {"cdpc", "cdpc_no_pref", "untrained_decoder", "bc", "expert", "random",
                                       "zero_action", "cdpc_cem", "cdpc_mppi", "bc_top_10", "bc_top_20", "bc_top_50",
                                       "sac_off_tr", "sac_off_rm", "dcc", "mpc_dcc", "cmd", "mpc_cmd", "cat_tr",
                                       "mpc_cat_tr", "naive_cdpc"}
    assert set(summary["preference_accuracy"]) == {"cdpc", "cdpc_no_pref", "untrained_decoder", "dcc", "cmd", "cat_tr"}
    assert summary["target_interactions"]["cat_tr"] >= 128  # the smoke budget, plus the normaliser's steps
    assert set(summary["targets"]) == {"cdpc_above_bc", "cdpc_above_cdpc_no_pref", "cdpc_above_untrained_decoder",
                                       "cdpc_zero_normalized_score_at_least_0.9",
                                       "cdpc_closes_half_the_gap_from_bc_to_expert"}
    methods_ = summary["methods"]
    share = (methods_["cdpc"]["mean"] - methods_["bc"]["mean"]) / (methods_["expert"]["mean"] - methods_["bc"]["mean"])
    assert summary["gap_share_from_bc_to_expert"] == pytest.approx(share)
    assert summary["targets"]["cdpc_closes_half_the_gap_from_bc_to_expert"] == (share >= 0.5)
    assert summary["targets"]["cdpc_zero_normalized_score_at_least_0.9"] == \
        (methods_["cdpc"]["zero_normalized_score"] >= 0.9)
    project = smoke_pipeline.copy(tmp_path / "project")  # (what follows changes it)
    second = dvc(project, "repro")
    assert "Running stage" not in second and "up to date" in second
    text = (project / "params.yaml").read_text()
    # A comment makes nothing stale...
    (project / "params.yaml").write_text(text + "# a note\n")
    assert _stale_stages(project) == set()
    # ...a planner param makes the stages that plan stale, and only those: read off `dvc status`
    # (rerunning them takes minutes; what reads their outputs follows, as the last step shows)...
    (project / "params.yaml").write_text(text.replace("samples: 8", "samples: 9"))
    assert _stale_stages(project) == set(PLANNER_STAGES)
    # ...a gridworld param, the gridworld alone; the claims table follows once the gridworld's
    # metrics change (here: as if it had rerun)...
    (project / "params.yaml").write_text(text.replace("n_inits: 20\n", "n_inits: 21\n"))
    assert _stale_stages(project) == {"gridworld"}
    (project / "params.yaml").write_text(text)
    metrics = project / "metrics" / "gridworld.json"
    original = metrics.read_bytes()
    metrics.write_bytes(original + b"\n")
    assert _stale_stages(project) == {"gridworld", "claims"}  # gridworld: its output changed
    metrics.write_bytes(original)
    # ...and a teacher param reruns the target data and what learns from it, never the experts.
    # The data stage runs for real; what learns from it is read off `dvc status` instead of
    # rerun (its 11 stages would take minutes). The data sweeps' D_tar read the teacher's params too.
    (project / "params.yaml").write_text(text.replace("flip_ratio: 0.0", "flip_ratio: 0.1"))
    # (and the data sweeps' figures: a sweep of flip_ratio pairs each value with params.yaml's)
    assert _stale_stages(project) == {"data_target@Reacher-3joints-v0", *DATA_SWEEP_DATA, *DATA_SWEEP_FIGURES}
    dvc(project, "repro", "data_target@Reacher-3joints-v0")
    # the task's copy of its inputs is next; what learns from it follows once it has run
    assert _stale_stages(project) == {"task_inputs@reacher-3joints", *DATA_SWEEP_DATA, *DATA_SWEEP_FIGURES}
    dvc(project, "repro", "task_inputs@reacher-3joints")
    # the figures read only those stages' outputs: they rerun after them
    assert _stale_stages(project) == ((set(CDPC_STAGES) - {"cdpc_figures@reacher-3joints"}) | set(SWEEP_STAGES)
                                      | set(PLANNING_ANALYSES) | set(DATA_SWEEP_DATA) | set(DATA_SWEEP_FIGURES))
    assert "zero_dcc_loss_decoders" in dvc(project, "metrics", "show")
    assert "preferences.flip_ratio" in dvc(project, "params", "diff")


def test_stage_rejects_unknown_items(project_copy):
    project = project_copy(profile="smoke")
    with pytest.raises(stage.StageError, match="one of: Reacher-3joints-v0"):
        stage.run("expert_target", "Reacher-4joints-v0", root=project)
    with pytest.raises(stage.StageError, match="takes no item"):
        stage.run("gridworld", "x", root=project)
