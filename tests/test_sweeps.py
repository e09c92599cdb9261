"""Sweeps as pipeline data: the params section, its stage items, and one sweep end to end (smoke profile).

A sweep (params `sweeps.<name>`) varies one planner key on validation episodes; each (task,
seed, value) is one item of stage sweep_<name>, and sweep_figures@<name> aggregates them.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml

from cdpc import config, stage
from cdpc.study import condition_name
from conftest import ROOT, params_error as _error


# ------------------------------------------------------------------ the params section


@pytest.mark.parametrize("key, expected", [
    ("mpc.noise_stdd", "expected one of mpc.horizon"),  # misspelled
    ("mpc.noise_on", "mpc.noise_std"),                  # not numeric
    ("decoder.lr", "mpc.init_std"),                     # not the planner's: a sweep reruns the planner only
    ("noise_std", "mpc.temperature"),
])
def test_a_sweep_key_must_be_a_numeric_planner_key(raw, key, expected):
    raw["sweeps"]["planner_noise"]["key"] = key
    message = _error(raw)
    assert f"sweeps.planner_noise.key = {key!r} is not allowed" in message and expected in message


@pytest.mark.parametrize("sweep, value, expected", [
    ("planner_noise", -0.1, "which mpc.noise_std does not allow: expected a finite number >= 0"),
    ("planner_init_std", 0.0, "which mpc.init_std does not allow: expected a finite number > 0"),
])
def test_a_sweep_value_obeys_its_keys_own_rule(raw, sweep, value, expected):
    raw["sweeps"][sweep]["values"] = [0.05, value]
    message = _error(raw)
    assert f"sweeps.{sweep}.values has {value!r}" in message and expected in message


@pytest.mark.parametrize("values, expected", [
    ([0.05, float("inf")], "finite numbers"), ([0.05, True], "finite numbers"), ([0.05, "0.1"], "finite numbers"),
    ([0.05, 0.05], "distinct"), ([], "non-empty"), (0.05, "a non-empty list"),
])
def test_sweep_values_are_distinct_finite_numbers(raw, values, expected):
    raw["sweeps"]["planner_noise"]["values"] = values
    message = _error(raw)
    assert f"sweeps.planner_noise.values = {values!r} is not allowed" in message and expected in message


def test_an_integer_key_takes_integer_values(raw):
    raw["sweeps"]["planner_noise"]["key"] = "mpc.horizon"
    raw["sweeps"]["planner_noise"]["values"] = [10, 20.5]
    assert "which mpc.horizon does not allow: expected an integer >= 1" in _error(raw)
    raw["sweeps"]["planner_noise"]["values"] = [10, 20]
    config.parse(raw)


def test_an_unknown_method_names_the_planners(raw):
    raw["sweeps"]["planner_init_std"]["methods"] = ["cem", "ilqr"]
    message = _error(raw)
    assert "sweeps.planner_init_std.methods = ['cem', 'ilqr'] is not allowed" in message
    assert "random_shooting, cem, mppi" in message


def test_a_method_must_read_the_swept_key(raw):
    raw["sweeps"]["planner_noise"]["methods"] = ["random_shooting", "cem"]
    message = _error(raw)
    assert "cem does not read mpc.noise_std" in message and "mpc.init_std" in message


@pytest.mark.parametrize("axis, value, expected", [
    ("tasks", ["reacher-3joints", "reacher-4joints"], "['reacher-4joints'] not in study.tasks"),
    ("tasks", ["reacher-9joints"], "distinct names from: reacher-3joints"),
    ("seeds", [0, 7], "[7] not in study.seeds = [0, 1, 2, 3, 4]"),
    ("seeds", [0, 1.5], "distinct integers"),
])
def test_a_sweep_runs_on_tasks_and_seeds_the_study_trains(raw, axis, value, expected):
    raw["sweeps"]["planner_noise"][axis] = value
    message = _error(raw)
    assert f"sweeps.planner_noise.{axis} = {value!r} is not allowed" in message and expected in message


def test_a_condition_is_checked_with_the_rest_of_the_planner(raw):
    raw["sweeps"]["planner_init_std"].update(key="mpc.elites", values=[2, 60], methods=["cem"])
    message = _error(raw)
    assert "sweeps.planner_init_std at mpc.elites = 60" in message and "at most mpc.samples = 50" in message


def test_a_sweep_needs_every_setting_and_no_other(raw):
    del raw["sweeps"]["planner_noise"]["episodes"]
    assert "missing key sweeps.planner_noise.episodes" in _error(raw)
    raw = config.read_yaml(ROOT / "params.yaml")
    raw["sweeps"]["planner_nois"] = raw["sweeps"].pop("planner_noise")
    with pytest.raises(config.ParamsError, match="sweeps.planner_nois has no stage sweep_planner_nois in dvc.yaml "
                                                 "\\(did you mean 'planner_noise'\\?\\)"):
        config.check_sweep_stages(config.parse(raw), config.read_yaml(ROOT / "dvc.yaml"), "params.yaml")


def test_the_condition_is_mpc_with_one_key_replaced():
    params = config.load(ROOT / "params.yaml")
    condition = config.sweep_condition(params.mpc, "mpc.init_std", 0.3, ["cem", "mppi"])
    assert condition == dataclasses.replace(params.mpc, init_std=0.3)
    assert params.mpc.init_std == 0.05  # params themselves untouched


def test_a_cut_profile_cuts_the_sweeps():
    from cdpc import profiles

    paper = config.load_raw(ROOT / "params.yaml", "paper")
    cut = profiles.restrict(paper, ["halfcheetah-3legs"], [1, 4])
    for sweep in cut["sweeps"].values():
        assert sweep["tasks"] == ["halfcheetah-3legs"] and sweep["seeds"] == [1]  # none named: the first
    config.parse(cut)


def _agent_actions(planner: str, **settings) -> np.ndarray:
    """Three actions of the agent `cross_domain_agent` builds from params-like `settings`."""
    import torch

    from cdpc.envs import pair
    from cdpc.models import BCPolicy, EnsembleDynamics, StateDecoder
    from cdpc.mpc import cross_domain_agent

    torch.manual_seed(0)
    domains = pair("reacher-3joints")
    mpc = config.MPCParams(**{"horizon": 5, "samples": 16, "noise_std": 0.3, "noise_on": "all", "iterations": 2,
                              "elites": 4, "init_std": 0.3, "temperature": 1.0, **settings})
    bc, dynamics = BCPolicy(13, 3), EnsembleDynamics(13, 3, members=3, hidden=16, layers=2)
    decoder = StateDecoder(13, domains.source_obs_dim, hidden=16)
    agent = cross_domain_agent(decoder, bc=bc, dynamics=dynamics, domains=domains, settings=mpc,
                               action_low=-np.ones(3), action_high=np.ones(3), seed=0, planner=planner)
    agent.reset(3)
    observations = np.random.default_rng(0).uniform(-1, 1, (3, 13)).astype(np.float32)
    return np.array([agent(obs) for obs in observations])


PERTURBED = {"horizon": 3, "samples": 5, "noise_std": 0.0, "noise_on": "first", "iterations": 3, "elites": 2,
             "init_std": 0.05, "temperature": 0.05}


@pytest.mark.parametrize("planner", config.PLANNERS)
def test_planner_keys_are_the_keys_each_planner_reads(planner):
    """config.PLANNER_KEYS, by which a sweep's methods are checked, is what the agent reads."""
    assert set(PERTURBED) == {f.name for f in dataclasses.fields(config.MPCParams)}
    base = _agent_actions(planner)
    for key, value in PERTURBED.items():
        changed = not np.array_equal(base, _agent_actions(planner, **{key: value}))
        assert changed == (key in config.PLANNER_KEYS[planner]), f"{planner}, mpc.{key}"


def test_the_sweep_figure_says_what_its_band_is():
    import pandas as pd

    from cdpc import plots

    summary = pd.DataFrame([{"task": "reacher-3joints", "method": m, "value": v, "mean": -10 - v, "low": -11 - v,
                             "high": -9 - v} for m in ("cem", "mppi") for v in (0.0, 0.05, 0.3)])
    fig = plots.plot_sweep(summary, "mpc.init_std", "a sweep", plots.sweep_note(3, 10), current=0.05)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.texts] == ["mean of 3 seeds × 10 validation episodes; "
                                                "band: 95% t-interval over the 30 returns"]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "0.05", "0.3"]  # the values tried
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["CDPC + CEM", "CDPC + MPPI", "params.yaml: 0.05"]
    fig = plots.plot_sweep(summary, "mpc.init_std", "a sweep", plots.sweep_note(1, 1), current=0.07)
    assert "params.yaml" not in " ".join(t.get_text() for t in fig.axes[0].get_legend().get_texts())
    assert fig.axes[0].texts[0].get_text() == "one seed, one validation episode: no band"


# ------------------------------------------------------------------ the stages


def _dvc_stages(root) -> dict:
    """Every stage DVC reads from dvc.yaml in `root`: address -> its resolved stage."""
    from dvc.repo import Repo
    from dvc.scm import NoSCM

    with Repo(str(root), scm=NoSCM(str(root)), uninitialized=True) as repo:
        return {s.addressing: s for s in repo.index.stages}


def test_each_condition_is_one_dvc_stage_and_one_file():
    params = config.load(ROOT / "params.yaml")
    items = stage.STAGES["sweep_planner"].items(params)
    expected = [f"{name}/{task}/{seed}/{condition_name(value)}" for name, sweep in config.sweeps(params).items()
                for task in sweep.tasks for seed in sweep.seeds for value in sweep.values]
    assert items == expected and "planner_noise/reacher-3joints/2/0.0" in items
    assert len(items) == sum(len(s.tasks) * len(s.seeds) * len(s.values) for s in config.sweeps(params).values())
    dvc = _dvc_stages(ROOT)
    addresses = [stage.dvc_address("sweep_planner", item) for item in items]
    assert addresses[0] == "sweep_planner_noise@reacher-3joints-0-0.0"
    # the runner's names are DVC's (str(value) is how DVC writes a matrix value), every one
    assert set(addresses) == {a for a in dvc if a.startswith("sweep_planner")}
    outputs = [str(out.def_path) for a in addresses for out in dvc[a].outs]
    assert len(outputs) == len(set(outputs))  # no two conditions write the same file
    for item, address in zip(items, addresses):
        name, task, seed, value = item.split("/")
        assert f"metrics/sweeps/{name}/{task}/seed{seed}/{value}.json" in [str(o.def_path) for o in dvc[address].outs]
        assert all(out.persist for out in dvc[address].outs)
    assert stage.STAGES["sweep_figures"].items(params) == ["planner_noise", "planner_init_std"]
    assert {a for a in dvc if a.startswith("sweep_figures")} == {"sweep_figures@planner_noise",
                                                                "sweep_figures@planner_init_std"}


def test_a_condition_gets_its_value_and_the_rest_of_mpc():
    params = config.load(ROOT / "params.yaml")
    cell = stage.STAGES["sweep_planner"].parameters(params, "planner_init_std/reacher-3joints/1/0.3")
    assert cell["value"] == 0.3 and cell["key"] == "mpc.init_std" and cell["seed"] == 1
    assert cell["methods"] == ["cem", "mppi"] and cell["mpc"] == config.section_dict(params, "mpc")
    assert cell["episodes"] == params.sweeps["planner_init_std"].episodes
    figures = stage.STAGES["sweep_figures"].parameters(params, "planner_init_std")
    assert figures["current"] == params.mpc.init_std and figures["values"] == [0.02, 0.05, 0.1, 0.3]


def test_a_sweep_name_must_name_stages_and_folders(raw):
    raw["sweeps"]["Planner-Noise"] = raw["sweeps"].pop("planner_noise")
    assert "sweeps has the name 'Planner-Noise', which is not allowed" in _error(raw)


def test_every_sweep_has_its_dvc_block():
    """DVC's matrix cannot take a sweep's axes from its name: each sweep has a block of its own."""
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    names = list(config.sweeps(config.load(ROOT / "params.yaml")))
    assert sorted(n for n in stages if n.startswith("sweep_") and n != "sweep_figures") == \
        sorted(f"sweep_{n}" for n in names)
    for name in names:
        block = stages[f"sweep_{name}"]
        assert block["matrix"] == {axis: f"${{sweeps.{name}.{axes}}}"
                                   for axis, axes in (("task", "tasks"), ("seed", "seeds"), ("value", "values"))}
        assert block["cmd"] == ("python -m cdpc.stage sweep_planner "
                                f"{name}/${{item.task}}/${{item.seed}}/${{item.value}}")
        assert block["params"][:3] == [f"sweeps.{name}.{key}" for key in ("key", "methods", "episodes")]
        paths = [next(iter(out)) for out in block["outs"] + block["metrics"]]
        assert all(f"/{name}/" in path for path in paths), paths


def test_a_condition_not_in_params_is_refused(project_copy):
    project = project_copy(profile="smoke")
    with pytest.raises(stage.StageError, match="one of: planner_noise/reacher-3joints/0/0.0"):
        stage.run("sweep_planner", "planner_noise/reacher-3joints/0/0.2", root=project)


def test_a_sweep_runs_end_to_end_on_validation_episodes(smoke_pipeline):
    """Two conditions of planner_noise and its figures, as the shared smoke pipeline ran them."""
    from cdpc import evaluate
    from cdpc.models import StateDecoder
    from cdpc.protocol import Protocol
    from cdpc.study import SweepFiles, TaskFiles
    from cdpc.threads import torch_threads

    project = smoke_pipeline.root
    params = config.load(project / "params.yaml")
    sweep = params.sweeps["planner_noise"]
    assert sweep.values == [0.0, 0.1] and sweep.seeds == [0] and sweep.episodes == 2

    files = SweepFiles(project, "planner_noise")
    conditions = {value: json.loads(files.condition("reacher-3joints", 0, value).read_text()) for value in sweep.values}
    folder = files.condition("reacher-3joints", 0, 0.0).parent
    assert sorted(p.name for p in folder.iterdir()) == ["0.0.json", "0.1.json"]  # one file a condition
    for value, condition in conditions.items():
        assert condition["value"] == value and condition["key"] == "mpc.noise_std"
        assert condition["reset_seeds"] == [evaluate.VALIDATION_SEED, evaluate.VALIDATION_SEED + 1]
        assert len(condition["returns"]["random_shooting"]) == 2
    assert conditions[0.0]["returns"] != conditions[0.1]["returns"]  # each condition its own planner

    # the returns are the validation episodes' (recomputed here), never the evaluation's
    task_files = TaskFiles(project, "reacher-3joints")
    settings = config.sweep_condition(params.mpc, "mpc.noise_std", 0.1, ["random_shooting"])
    episodes = dataclasses.replace(params.evaluation, episodes=2, validation_episodes=2)
    protocol = Protocol(task_files, 0, planner=settings, evaluation=episodes, gamma=params.decoder.gamma)
    agent = protocol.agent(StateDecoder.load(task_files.decoder(0, "cdpc") / "decoder.pt"))
    with torch_threads(1):
        validation = protocol.returns(agent, "validation", validation=True)
        test = protocol.returns(agent, "evaluation")
    assert np.allclose(validation, conditions[0.1]["returns"]["random_shooting"], rtol=0, atol=1e-9)
    assert not np.allclose(test, validation)

    summary = json.loads(files.summary(".json").read_text())
    assert summary["params_value"] == 0.05 and set(summary["conditions"]["reacher-3joints"]["random_shooting"]) == \
        {"0.0", "0.1"}
    best = max(sweep.values, key=lambda v: np.mean(conditions[v]["returns"]["random_shooting"]))
    choice = summary["choice"]["reacher-3joints"]["random_shooting"]
    assert choice["value"] == best and choice["differs_from_params"]  # 0.05 is not among the smoke values
    assert summary["notes"] and "params.yaml has 0.05" in summary["notes"][0]
    assert "95% t-interval over the 2 returns" in summary["interval"]
    for suffix in (".png", ".pdf"):
        assert files.figure.with_suffix(suffix).stat().st_size > 1000

