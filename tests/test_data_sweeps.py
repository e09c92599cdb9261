"""Data sweeps (params data_sweeps; Fig. 5, 9, 10): D_tar recollected with one key changed, every
stage of the sweep rerun on it under a condition SWEEP/VALUE with files of its own."""

from __future__ import annotations

import json

import pandas as pd
import pytest
import yaml

from cdpc import config, stage
from cdpc.study import DataSweepFiles, TaskFiles
from conftest import ROOT, params_error as _error
from test_sweeps import _dvc_stages


# ------------------------------------------------------------------ params

@pytest.mark.parametrize("key, value, expected", [
    ("values", [0.2], "params.yaml's own data.expert_ratio: the main study's runs are that condition"),
    ("values", [1.5], "data_sweeps.expert_share.values has 1.5, which data.expert_ratio does not allow"),
    ("key", "mpc.samples", "data_sweeps.expert_share.key = 'mpc.samples' is not allowed"),
    ("methods", ["baselines"], "it needs evaluate"),
    ("methods", ["evaluate", "cat_tr"], "data_sweeps.expert_share.methods = ['evaluate', 'cat_tr'] is not allowed"),
    ("seeds", [0, 7], "data_sweeps.expert_share.seeds = [0, 7] is not allowed: [7] not in study.seeds"),
])
def test_a_data_sweep_names_what_is_wrong(raw, key, value, expected):
    raw["data_sweeps"]["expert_share"][key] = value
    assert expected in _error(raw)


def test_every_data_sweep_needs_its_blocks(tmp_path):
    pipeline = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    del pipeline["stages"]["label_flips_evaluate"]
    params = config.load(ROOT / "params.yaml")
    with pytest.raises(config.ParamsError, match="data_sweeps.label_flips has no stage label_flips_evaluate"):
        config.check_sweep_stages(params, pipeline, "params.yaml")


def test_a_block_for_a_method_the_sweep_does_not_list_is_refused():
    pipeline = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    pipeline["stages"]["expert_share_baselines"] = pipeline["stages"]["target_size_baselines"]
    params = config.load(ROOT / "params.yaml")
    with pytest.raises(config.ParamsError, match=r"stage expert_share_baselines, but data_sweeps.expert_share.methods "
                                                 r"= \['evaluate'\] does not list baselines"):
        config.check_sweep_stages(params, pipeline, "params.yaml")


def test_a_condition_sets_its_key_and_cuts_the_study():
    params = config.load(ROOT / "params.yaml")
    condition = config.data_condition(params, "label_flips/0.2")
    assert condition.preferences.flip_ratio == 0.2 and condition.data == params.data
    assert condition.study.seeds == params.data_sweeps["label_flips"].seeds
    assert list(condition.study.tasks) == params.data_sweeps["label_flips"].tasks
    assert config.data_condition(params, "target_size/10000").data.transitions == 10000
    with pytest.raises(config.ParamsError, match="no data sweep 'nope'; data_sweeps: target_size, expert_share"):
        config.data_condition(params, "nope/1")
    with pytest.raises(config.ParamsError, match=r"values = \[0.0, 0.1, 0.5\] has no '0.3'"):
        config.data_condition(params, "expert_share/0.3")


def test_a_cut_profile_cuts_the_data_sweeps():
    from cdpc import profiles

    raw = profiles.restrict(config.load_raw(ROOT / "params.yaml"), seeds=[1, 3])
    assert all(sweep["seeds"] == [1] for sweep in raw["data_sweeps"].values())
    config.parse(raw)


# ------------------------------------------------------------------ files and stages

def test_a_condition_has_its_own_data_and_results_beside_the_main_studys_inputs():
    main, condition = TaskFiles(ROOT, "reacher-3joints"), TaskFiles(ROOT, "reacher-3joints", "expert_share/0.5")
    assert condition.target_dataset == ROOT / "data/conditions/expert_share/0.5/tasks/reacher-3joints/target/episodes"
    assert condition.run(1) == ROOT / "data/conditions/expert_share/0.5/cdpc/reacher-3joints/seed1"
    assert condition.metrics(1) == ROOT / "metrics/conditions/expert_share/0.5/cdpc/reacher-3joints/seed1"
    assert (condition.source_expert, condition.target_expert, condition.source_dataset) == \
        (main.source_expert, main.target_expert, main.source_dataset)
    assert TaskFiles(ROOT, "reacher-3joints", "") == main  # a notebook's default: the main study
    assert DataSweepFiles(ROOT, "expert_share").condition(0.5) == "expert_share/0.5"


def test_the_runners_names_and_items_are_dvcs():
    """Every condition stage DVC declares is one the runner runs under its own name, and no other."""
    params = config.load(ROOT / "params.yaml")
    declared = {a for a in _dvc_stages(ROOT) if a.split("@")[0] in
                {block for name, sweep in params.data_sweeps.items() for block in config.data_sweep_stages(name, sweep)}}
    runner = set()
    for name, sweep in params.data_sweeps.items():
        for value in sweep.values:
            condition = DataSweepFiles(ROOT, name).condition(value)
            for kind in config.data_sweep_stages(name, sweep):
                stage_name = kind[len(name) + 1:]
                under, _ = stage.condition_run(stage_name, stage.STAGES[stage_name], params, condition)
                for item in stage.condition_items(stage_name, stage.STAGES[stage_name], under):
                    runner.add(stage.dvc_address(stage_name, item, condition))
    per_value = {name: len(sweep.tasks) * (1 + len(sweep.seeds) * (2 + len(sweep.methods)))
                 for name, sweep in params.data_sweeps.items()}  # D_tar per task; models, decoder, methods per seed
    assert runner == declared
    assert len(declared) == sum(len(sweep.values) * per_value[name] for name, sweep in params.data_sweeps.items())


def test_under_a_condition_a_stage_gets_the_conditions_parameters():
    params = config.load(ROOT / "params.yaml")
    under, parameters = stage.condition_run("data_target", stage.STAGES["data_target"], params, "target_size/10000")
    cell = parameters(under, "reacher-3joints")
    assert (cell["env"], cell["task"], cell["condition"], cell["transitions"]) == \
        ("Reacher-3joints-v0", "reacher-3joints", "target_size/10000", 10000)
    under, parameters = stage.condition_run("evaluate", stage.STAGES["evaluate"], params, "expert_share/0.0")
    cell = parameters(under, "reacher-3joints/2")
    assert cell["condition"] == "expert_share/0.0" and cell["with_ablations"] is False
    assert stage.condition_items("decoder", stage.STAGES["decoder"], under) == \
        [f"reacher-3joints/{seed}/cdpc" for seed in params.data_sweeps["expert_share"].seeds]
    with pytest.raises(stage.StageError, match="stage 'cat_tr' takes no --condition"):
        stage.condition_run("cat_tr", stage.STAGES["cat_tr"], params, "expert_share/0.0")
    with pytest.raises(stage.StageError, match="stage 'baselines' is not one data sweep expert_share runs"):
        stage.condition_run("baselines", stage.STAGES["baselines"], params, "expert_share/0.0")
    with pytest.raises(ValueError, match="expected SWEEP/VALUE"):
        TaskFiles(ROOT, "reacher-3joints", "expert_share")


def test_a_condition_item_outside_the_sweep_is_refused(project_copy):
    project = project_copy(profile="smoke")
    with pytest.raises(stage.StageError, match="under condition expert_share/0.5 needs an item, one of: "
                                               "reacher-3joints/0"):
        stage.run("models", "reacher-3joints/1", root=project, condition="expert_share/0.5")
    with pytest.raises(config.ParamsError, match="has no '0.7'"):
        stage.run("models", "reacher-3joints/0", root=project, condition="expert_share/0.7")


# ------------------------------------------------------------------ the smoke pipeline's conditions

def test_each_condition_learns_from_its_own_d_tar(smoke_pipeline):
    project = smoke_pipeline.root
    data = project / "metrics" / "conditions"
    main = json.loads((project / "metrics" / "data" / "Reacher-3joints-v0.json").read_text())
    size = json.loads((data / "target_size" / "4000" / "data" / "reacher-3joints.json").read_text())
    share = json.loads((data / "expert_share" / "0.5" / "data" / "reacher-3joints.json").read_text())
    flips = json.loads((data / "label_flips" / "0.2" / "data" / "reacher-3joints.json").read_text())
    assert size["transitions"] == 4000 and main["transitions"] == 2500
    assert share["expert_episode_share"] == pytest.approx(0.5, abs=0.05)
    # the same episodes as the main study's D_tar (the same seed and expert); only the labels differ
    main_files, flip_files = (sorted((root / "episodes").rglob("*")) for root in (
        project / "data" / "tasks" / "reacher-3joints" / "target",
        project / "data" / "conditions" / "label_flips" / "0.2" / "tasks" / "reacher-3joints" / "target"))
    assert [p.read_bytes() for p in main_files if p.is_file()] == [p.read_bytes() for p in flip_files if p.is_file()]
    assert flips["label_agreement_with_returns"] < main["label_agreement_with_returns"]
    # every stage of the sweep wrote under its condition; evaluate measured CDPC without the ablations
    seed0 = data / "expert_share" / "0.5" / "cdpc" / "reacher-3joints" / "seed0"
    assert {p.name for p in seed0.iterdir()} == {"models.json", "decoder_cdpc.json", "evaluate.json",
                                                  "evaluate_returns.csv", "evaluate_curve.csv"}
    methods = set(pd.read_csv(seed0 / "evaluate_returns.csv")["method"])
    assert methods == {"cdpc", "untrained_decoder", "bc", "expert", "random", "zero_action"}
    sized = data / "target_size" / "4000" / "cdpc" / "reacher-3joints" / "seed0"
    assert {"baselines.json", "sac_off_tr.json", "dcc.json", "cmd.json"} <= {p.name for p in sized.iterdir()}


def test_each_data_sweep_figure_pairs_every_value_with_the_main_study(smoke_pipeline):
    project = smoke_pipeline.root
    for sweep, values, methods in (("target_size", ["2500", "4000"], {"bc_top_20", "sac_off_tr", "dcc", "cmd"}),
                                   ("expert_share", ["0.2", "0.5"], set()), ("label_flips", ["0", "0.2"], set())):
        summary = json.loads((project / "metrics" / "data_sweeps" / f"{sweep}.json").read_text())
        returns = summary["returns"]["reacher-3joints"]
        assert list(returns) == values, sweep
        assert {"cdpc", "bc", "untrained_decoder", "expert"} | methods <= set(returns[values[1]])
        differences = summary["cdpc_minus"]["reacher-3joints"]
        assert "cdpc_at_main_value" in differences[values[1]] and "bc" in differences[values[0]]
        assert "crossed bootstrap over seeds and initial states" in summary["interval"]
        figure = project / "figures" / "data_sweeps" / sweep / "reacher-3joints.png"
        assert figure.stat().st_size > 10_000, sweep
    assert "cat_tr" in json.loads((project / "metrics" / "data_sweeps" / "target_size.json").read_text())[
        "references"]["reacher-3joints"]
