"""Params validation: every bad input gives one clear line naming key, value and what is allowed."""

from __future__ import annotations

import copy
import shutil

import pytest
import yaml

from cdpc import config, stage
from cdpc.envs.pairs import PAIR_NAMES, task_envs
from conftest import ROOT, params_error as _error


@pytest.mark.parametrize("profile", [None, "smoke", "paper"])
def test_every_profile_is_valid(profile):
    params = config.load(ROOT / "params.yaml", profile=profile)
    assert params.gridworld.n_inits >= 20  # the study's claim needs at least 20 initialisations


def test_paper_profile_is_the_papers_scale():
    params = config.load(ROOT / "params.yaml", profile="paper")
    assert params.study.seeds == [0, 1, 2, 3, 4]
    assert params.data.transitions == 500_000
    assert set(params.study.tasks) == set(PAIR_NAMES)


def test_unknown_task_name(raw):
    raw["study"]["tasks"] = {**task_envs(["reacher-3joints"]), "reacher-7joints": {"source": "X-v0", "target": "Y-v0"}}
    message = _error(raw)
    assert "study.tasks" in message and "reacher-7joints" in message and "reacher-6joints" in message


def test_a_task_with_other_envs_than_the_registrys(raw):
    raw["study"]["tasks"] = {"reacher-3joints": {"source": "Reacher-obsreward-v0", "target": "Reacher-4joints-v0"}}
    message = _error(raw)
    assert "study.tasks" in message and "Reacher-3joints-v0" in message  # the expected mapping is shown


def test_a_list_of_tasks_says_how_the_mapping_is_written(raw):
    raw["study"]["tasks"] = ["reacher-3joints"]
    message = _error(raw)
    assert "study.tasks" in message and "reacher-3joints: {'source': 'Reacher-obsreward-v0'" in message


def test_negative_size(raw):
    raw["data"]["transitions"] = -5
    message = _error(raw)
    assert "data.transitions = -5" in message and "integer >= 1" in message


def test_probability_out_of_range(raw):
    raw["data"]["expert_ratio"] = 1.5
    message = _error(raw)
    assert "data.expert_ratio = 1.5" in message and "[0, 1]" in message


def test_misspelled_key_suggests_the_right_one(raw):
    raw["gridworld"]["n_init"] = raw["gridworld"].pop("n_inits")
    message = _error(raw)
    assert "gridworld.n_init" in message and "did you mean 'n_inits'" in message


def test_misspelled_section(raw):
    raw["gridwrld"] = raw.pop("gridworld")
    assert "did you mean 'gridworld'" in _error(raw)


@pytest.mark.parametrize(
    "key, value, expected",
    [
        ("n_inits", "20", "integer"),
        ("n_inits", 2.5, "integer"),
        ("n_inits", True, "integer"),  # YAML's true is not a number
        ("lr", "fast", "number"),
        ("lr", 0, "> 0"),
        ("trajectories", "spiral", "self_avoiding, random"),
    ],
)
def test_wrong_type_or_choice(raw, key, value, expected):
    raw["gridworld"][key] = value
    message = _error(raw)
    assert f"gridworld.{key}" in message and expected in message


def test_missing_key(raw):
    del raw["gridworld"]["seed"]
    assert "missing key gridworld.seed" in _error(raw)


def test_unknown_profile_lists_the_known_ones():
    with pytest.raises(config.ParamsError, match="known profiles: default, paper, smoke"):
        config.load(ROOT / "params.yaml", profile="huge")


def test_corrupt_yaml_names_the_file(tmp_path):
    bad = tmp_path / "params.yaml"
    bad.write_text("gridworld: [unclosed\n")
    with pytest.raises(config.ParamsError, match=r"params.yaml:2:1: not valid YAML: expected ',' or '\]'"):
        config.load(bad)


def test_cli_check_exit_codes(tmp_path, capsys, raw):
    assert config.main(["check", str(ROOT / "params.yaml")]) == 0
    raw["data"]["expert_ratio"] = -0.1
    bad = tmp_path / "params.yaml"
    bad.write_text(yaml.safe_dump(raw))
    assert config.main(["check", str(bad)]) == 2
    assert "data.expert_ratio = -0.1" in capsys.readouterr().err


def test_bad_params_fail_the_stage_before_anything_is_written(project_copy):
    project = project_copy(overrides={"gridworld": {"steps": -1}})
    metrics = project / "metrics" / "gridworld.json"
    metrics.parent.mkdir()
    metrics.write_text('{"old": true}')
    with pytest.raises(config.ParamsError, match="gridworld.steps = -1"):
        stage.run("gridworld", root=project)
    assert metrics.read_text() == '{"old": true}'  # nothing overwritten
    assert not (project / "data").exists()


def test_unknown_stage():
    with pytest.raises(stage.StageError, match="known stages: gridworld"):
        stage.run("gridwold", root=ROOT)


def test_a_task_needs_its_experts_listed(raw):
    raw["study"]["tasks"] = task_envs(["reacher-3joints", "halfcheetah-3legs"])
    message = _error(raw)
    assert "halfcheetah-3legs" in message and "HalfCheetah-obsreward-v0" in message and "experts.source_steps" in message
    raw["experts"]["source_steps"]["HalfCheetah-obsreward-v0"] = 100
    message = _error(raw)
    assert "HalfCheetah-3legs-v0" in message and "experts.target_steps" in message


def test_a_source_env_is_not_a_target(raw):
    raw["experts"]["target_steps"]["Reacher-obsreward-v0"] = 100
    message = _error(raw)
    assert "experts.target_steps.Reacher-obsreward-v0" in message and "Reacher-6joints-v0" in message


def test_unknown_env_name_lists_the_known_ones(raw):
    raw["experts"]["target_steps"]["Reacher-9joints-v0"] = 10
    message = _error(raw)
    assert "experts.target_steps.Reacher-9joints-v0" in message and "Reacher-6joints-v0" in message


def test_expert_steps_must_be_positive(raw):
    raw["experts"]["source_steps"]["Reacher-obsreward-v0"] = 0
    assert "experts.source_steps.Reacher-obsreward-v0 = 0" in _error(raw)


def test_nested_sac_settings_are_validated(raw):
    raw["experts"]["sac"]["net_arch"] = [256, 0]
    assert "experts.sac.net_arch" in _error(raw)
    raw["experts"]["sac"]["net_arch"] = [256, 256]
    raw["experts"]["sac"]["batchsize"] = 64
    assert "did you mean 'batch_size'" in _error(raw)


@pytest.mark.parametrize("key, value", [("flip_ratio", 1.5), ("teacher", "oracle"), ("temperature", 0)])
def test_preference_params(raw, key, value):
    raw["preferences"][key] = value
    assert f"preferences.{key}" in _error(raw)


def test_profile_command_passes_every_override_to_dvc():
    from cdpc import profiles

    command = profiles.dvc_command(ROOT, "smoke")
    assert command[1:4] == ["-m", "dvc", "exp"] and "run" in command
    overrides = [command[i + 1] for i, arg in enumerate(command) if arg == "-S"]
    assert "gridworld.n_inits=20" in overrides
    assert not any(o.startswith("study.tasks") for o in overrides)  # unchanged values are not passed
    assert "experts.target_steps.Reacher-3joints-v0=300" in overrides
    assert "~experts.target_steps.Reacher-4joints-v0" in overrides  # a profile chooses its envs


def test_a_profile_written_into_params_is_what_dvc_exp_would_run(tmp_path):
    """cdpc-profile smoke --write (for cdpc.distributed): params.yaml becomes the merged profile."""
    from cdpc import profiles

    for name in ("params.yaml", "profiles"):
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy)(ROOT / name, tmp_path / name)
    profiles.write_params(tmp_path, "smoke", seeds=[0])
    assert config.load_raw(tmp_path / "params.yaml") == profiles.merged_params(ROOT, "smoke", seeds=[0])
    assert config.load(tmp_path / "params.yaml").gridworld.n_inits == 20
    with pytest.raises(config.ParamsError, match="--tasks: unknown task 'nope'"):
        profiles.write_params(tmp_path, "smoke", tasks=["nope"])


def test_a_profile_for_some_tasks_and_seeds_trains_only_their_experts():
    from cdpc import profiles

    paper = config.load_raw(ROOT / "params.yaml", "paper")
    cut = profiles.restrict(paper, ["reacher-3joints", "halfcheetah-3legs"], [0, 1])
    assert cut["study"] == {**paper["study"], "tasks": task_envs(["reacher-3joints", "halfcheetah-3legs"]),
                            "seeds": [0, 1]}
    assert cut["experts"]["source_steps"] == {"Reacher-obsreward-v0": 200000, "HalfCheetah-obsreward-v0": 1000000}
    assert cut["experts"]["target_steps"] == {"Reacher-3joints-v0": 200000, "HalfCheetah-3legs-v0": 1000000}
    assert paper["study"]["seeds"] == [0, 1, 2, 3, 4]  # the profile itself is left as it was
    assert cut["model_noise"]["seeds"] == [0, 1]  # it plans with the models the cut trains
    config.parse(cut)
    command = profiles.dvc_command(ROOT, "paper", tasks=["reacher-3joints"], seeds=[0])
    overrides = [command[i + 1] for i, arg in enumerate(command) if arg == "-S"]
    assert "study.seeds=[0]" in overrides and "data.transitions=500000" in overrides
    assert "~experts.target_steps.Reacher-4joints-v0" in overrides
    assert not any("HalfCheetah" in o or "IIWA" in o for o in overrides)


def test_the_headline_is_the_gridworld_and_reacher_on_three_seeds():
    """make headline: the default profile cut to seeds 0-2, and DVC told to run its two figure stages only."""
    from cdpc import profiles

    targets = ["gridworld", "cdpc_figures@reacher-3joints"]
    assert f"HEADLINE := {' '.join(targets)}" in (ROOT / "Makefile").read_text()
    command = profiles.dvc_command(ROOT, "default", targets, seeds=[0, 1, 2])
    overrides = [command[i + 1] for i, arg in enumerate(command) if arg == "-S"]
    assert command[-2:] == targets and "study.seeds=[0,1,2]" in overrides
    assert all("seeds" in o for o in overrides)  # the default profile otherwise


def test_a_profile_for_an_unknown_task_names_the_allowed_ones():
    from cdpc import profiles

    with pytest.raises(config.ParamsError, match="--tasks: unknown task 'reacher-9joints'; allowed: reacher-3joints"):
        profiles.dvc_command(ROOT, "paper", tasks=["reacher-9joints"])


def test_profile_overrides_reproduce_the_merged_params():
    """Applying the -S overrides to params.yaml gives exactly what config.load(profile) sees."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from cdpc import profiles

    for profile in ("smoke", "paper"):
        base = config.load_raw(ROOT / "params.yaml")
        result = copy.deepcopy(base)
        for override in OverridesParser.create().parse_overrides(profiles.overrides(base, config.load_raw(ROOT / "params.yaml", profile))):
            *path, last = override.key_or_group.split(".")
            node = result
            for key in path:
                node = node[key]
            if override.is_delete():
                del node[last]
            else:
                node[last] = override.value()
        assert result == config.load_raw(ROOT / "params.yaml", profile), profile


def test_profiles_replace_env_mappings_whole():
    smoke = config.load(ROOT / "params.yaml", profile="smoke")
    assert list(smoke.experts.target_steps) == ["Reacher-3joints-v0"]


@pytest.mark.parametrize("section, key, value, expected", [
    ("study", "seeds", [0, 0], "distinct integers"),
    ("study", "seeds", 3, "list of distinct integers"),
    ("decoder", "dcc_form", "gan", "one of simulator, model"),
    ("decoder", "gamma", 1.2, "[0, 1]"),
    ("mpc", "noise_on", "last", "one of first, all"),
    ("evaluation", "planners", ["cem", "ilqr"], "random_shooting"),
    ("target_models", "bc_top_fraction", 0.0, "(0, 1]"),
    ("dcc", "rounds", 0, "integer >= 1"),
    ("cmd", "lr", 0.0, "> 0"),
    ("cat_tr", "timesteps", "2e6", "integer"),
    ("naive_cdpc", "batch_pairs", -1, "integer >= 1"),
    ("dcc_check", "expert_ratio", 1.5, "[0, 1]"),
])
def test_cdpc_params(raw, section, key, value, expected):
    raw[section][key] = value
    message = _error(raw)
    assert f"{section}.{key}" in message and expected in message


def test_more_elites_than_samples_is_refused(raw):
    raw["mpc"]["elites"] = raw["mpc"]["samples"] + 1
    assert "mpc.elites" in _error(raw)


def test_cat_checkpoints_fall_between_rollouts(raw):
    raw["cat_tr"]["checkpoint_every"] = raw["cat_tr"]["n_steps"] + 1
    message = _error(raw)
    assert "cat_tr.checkpoint_every" in message and "multiple of cat_tr.n_steps" in message


def test_choices_match_the_library():
    from cdpc import decoder_training, mpc

    assert config.PLANNERS == mpc.PLANNERS
    assert config.DCC_FORMS == decoder_training.DCC_FORMS


def test_cdpc_stage_items_are_tasks_seeds_and_variants():
    params = config.load(ROOT / "params.yaml")
    assert stage.STAGES["evaluate"].items(params) == [f"reacher-3joints/{s}" for s in params.study.seeds]
    assert "reacher-3joints/0/no_pref" in stage.STAGES["decoder"].items(params)
    assert stage.STAGES["decoder"].parameters(params, "reacher-3joints/2/no_pref")["seed"] == 2


def test_robosuite_tasks_need_the_learned_dcc_form(raw):
    raw["study"]["tasks"] = task_envs(["panda-iiwa-lift"])
    for section in [*raw["sweeps"].values(), *raw["data_sweeps"].values(), raw["model_noise"]]:  # the study's tasks
        section["tasks"] = ["panda-iiwa-lift"]
    raw["experts"]["source_steps"]["Panda-Lift-v0"] = 10
    raw["experts"]["target_steps"]["IIWA-Lift-v0"] = 10
    message = _error(raw)
    assert "decoder.dcc_form" in message and "use dcc_form: model" in message
    raw["decoder"]["dcc_form"] = "model"
    config.parse(raw)
