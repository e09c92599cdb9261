"""Table 3 (App. F.1): the planner through a noisy dynamics model, and its stages.

The wrapper must add exactly the noise it says (std α × range per dimension, on every imagined
state), nothing at α = 0, and the same noise for the same seed; the stages pair every α with
α = 0 and SAC-Off-TR on the evaluation's initial states.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml

from cdpc import config, stage
from cdpc.data import PaddedEpisodes
from cdpc.imagination import Imagination
from cdpc.model_noise import NoisyDynamics, state_ranges
from cdpc.statistics import crossed_bootstrap
from cdpc.study import ModelNoiseFiles, TaskFiles
from test_imagination import GAMMA, H, HIGH, LOW, make_models

from conftest import ROOT


def imagination(dynamics, models, sizes) -> Imagination:
    bc, _, decoder = models
    _, _, a_src, reward = sizes
    return Imagination(bc, dynamics, decoder, reward, a_src, H, GAMMA, LOW, HIGH)


def test_without_noise_the_planner_scores_exactly_as_before():
    models, sizes = make_models("reacher3")
    d, a = sizes[0], sizes[1]
    state, noise = torch.randn(3, d), 0.3 * torch.randn(3, 12, H, a)
    exact = imagination(models[1], models, sizes).closed_loop(state, noise)
    quiet = imagination(NoisyDynamics(models[1], torch.zeros(d), seed=0), models, sizes).closed_loop(state, noise)
    for x, y in zip(exact, quiet):
        assert torch.equal(x, y)


def test_every_imagined_state_gets_noise_of_the_given_std():
    models, sizes = make_models("reacher3")
    d, a = sizes[0], sizes[1]
    std = torch.linspace(0.01, 0.5, d)
    exact = models[1].inference(torch.device("cpu"))
    noisy = NoisyDynamics(models[1], std, seed=3).inference(torch.device("cpu"))
    states, actions = torch.randn(5, 4000, d), torch.randn(5, 4000, a)
    residual = noisy.step(states, actions) - exact.step(states, actions)
    assert torch.allclose(residual.std(dim=(0, 1)), std, rtol=0.05)
    assert torch.allclose(residual.mean(dim=(0, 1)), torch.zeros(d), atol=0.02)
    # the nominal plan's one-member form draws from the same stream
    assert not torch.equal(noisy.first(1).step(states[:1], actions[:1]), exact.first(1).step(states[:1], actions[:1]))


def test_the_noise_is_the_seeds():
    models, sizes = make_models("reacher3")
    d, a = sizes[0], sizes[1]
    state, noise = torch.randn(2, d), 0.3 * torch.randn(2, 10, H, a)

    def scores(seed):
        return imagination(NoisyDynamics(models[1], torch.full((d,), 0.1), seed), models, sizes).closed_loop(
            state, noise)[2]

    assert torch.equal(scores(1), scores(1))
    assert not torch.equal(scores(1), scores(2))


def test_a_bad_std_is_refused():
    models, sizes = make_models("reacher3")
    with pytest.raises(ValueError, match="std must be 13 finite numbers >= 0"):
        NoisyDynamics(models[1], torch.zeros(4), seed=0)
    with pytest.raises(ValueError, match="std must be 13 finite numbers >= 0"):
        NoisyDynamics(models[1], -torch.ones(13), seed=0)


def test_ranges_are_each_dimensions_spread_over_real_states():
    class Episodes:  # what PaddedEpisodes reads: observations, episode starts and lengths
        observations = np.array([[0.0, 5.0], [2.0, 4.0], [1.0, 10.0],  # episode 0: 2 steps
                                 [-3.0, 6.0], [0.5, 6.0]])              # episode 1: 1 step
        episode_starts, episode_lengths, n_episodes = np.array([0, 2]), np.array([2, 1]), 2

    assert torch.equal(state_ranges(PaddedEpisodes(Episodes())), torch.tensor([5.0, 6.0]))


def test_alphas_are_checked_with_their_rule():
    raw = config.load_raw(ROOT / "params.yaml")
    raw["model_noise"]["alphas"] = [0.0, 1.5]
    with pytest.raises(config.ParamsError, match=r"model_noise.alphas = \[0.0, 1.5\].*numbers in \[0, 1\]"):
        config.parse(raw)
    raw["model_noise"]["alphas"] = [0.05, 0.1]  # no 0 to pair with: refused before any run
    with pytest.raises(config.ParamsError, match=r"model_noise.alphas = \[0.05, 0.1\].*that holds 0"):
        config.parse(raw)
    raw["model_noise"]["alphas"], raw["model_noise"]["seeds"] = [0.0], [7]
    with pytest.raises(config.ParamsError, match=r"model_noise.seeds = \[7\] is not allowed: \[7\] not in study.seeds"):
        config.parse(raw)


def test_the_stage_runs_over_its_matrix_of_params():
    """model_noise is no entry of STAGES: its items and parameters come from its dvc.yaml matrix."""
    params = config.load(ROOT / "params.yaml")
    spec = stage.stage_spec("model_noise", ROOT)
    items = spec.items(params)
    noise = params.model_noise
    assert len(items) == len(noise.tasks) * len(noise.seeds) * len(noise.alphas)
    assert items[:2] == [f"reacher-3joints/{noise.seeds[0]}/{noise.alphas[0]}",
                         f"reacher-3joints/{noise.seeds[0]}/{noise.alphas[1]}"]
    parameters = spec.parameters(params, f"reacher-3joints/{noise.seeds[1]}/{noise.alphas[2]}")
    assert (parameters["task"], parameters["seed"], parameters["alpha"]) == (
        "reacher-3joints", noise.seeds[1], noise.alphas[2])
    assert type(parameters["seed"]) is int and parameters["planner"] == noise.planner
    assert parameters["evaluation"]["episodes"] == params.evaluation.episodes


def test_a_matrix_axis_must_come_from_params(tmp_path):
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"model_noise": {
        "matrix": {"task": "${study.tasks}", "alpha": [0.0, 0.1]},
        "cmd": "python -m cdpc.stage model_noise ${item.task}/${item.alpha}"}}}))
    with pytest.raises(stage.StageError, match=r"matrix axis 'alpha' = \[0.0, 0.1\].*as \$\{section.key\}"):
        stage.pipeline_stage(tmp_path, "model_noise")


@pytest.mark.parametrize("matrix, cmd, params, expected", [
    ({"seed": "${study.seeds}", "task": "${study.tasks}"}, "${item.task}/${item.seed}", [],
     r"its cmd must be 'python -m cdpc.stage x \$\{item.seed\}/\$\{item.task\}'"),
    ({"task": "${study.tasks}", "alpha": "${model_noise.alphas}"}, "${item.task}/${item.alpha}", ["other.alpha"],
     r"\['alpha'\] name both a matrix axis and a params key"),
    ({"task": "${study.tasks}", "alpha": "${model_noise.planner}"}, "${item.task}/${item.alpha}", [],
     r"params key 'model_noise.planner' = 'random_shooting': expected a list or a mapping"),
    ({"task": "${study.tasks}", "alpha": "${model_noise.nothing}"}, "${item.task}/${item.alpha}", [],
     r"params key 'model_noise.nothing', which params.yaml has not"),
])
def test_a_matrix_stage_is_checked_against_its_cmd_and_params(tmp_path, matrix, cmd, params, expected):
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"x": {
        "matrix": matrix, "cmd": f"python -m cdpc.stage x {cmd}", "params": params}}}, sort_keys=False))
    with pytest.raises(stage.StageError, match=expected):
        spec = stage.pipeline_stage(tmp_path, "x")
        spec.items(config.load(ROOT / "params.yaml"))


def test_table3_runs_end_to_end_on_the_evaluation_episodes(smoke_pipeline):
    """The smoke pipeline's two conditions (α 0 and 0.1, seed 0), the table and the claims row."""
    project = smoke_pipeline.root
    params = config.load(project / "params.yaml")
    assert params.model_noise.alphas == [0.0, 0.1] and params.model_noise.seeds == [0]
    files, task_files = ModelNoiseFiles(project), TaskFiles(project, "reacher-3joints")
    conditions = {alpha: json.loads(files.condition("reacher-3joints", 0, alpha).read_text())
                  for alpha in params.model_noise.alphas}
    evaluation = json.loads((task_files.metrics(0) / "evaluate.json").read_text())
    import pandas as pd
    returns = pd.read_csv(task_files.metrics(0) / "evaluate_returns.csv", float_precision="round_trip")
    cdpc = returns[returns["method"] == "cdpc"].sort_values("episode")["return"].to_list()
    assert conditions[0.0]["returns"] == cdpc  # no noise: exactly the evaluation's CDPC
    assert conditions[0.1]["returns"] != cdpc
    assert conditions[0.1]["reset_seeds"] == list(range(params.evaluation.episodes))
    assert len(conditions[0.1]["state_ranges"]) == 13 and min(conditions[0.1]["state_ranges"]) > 0
    assert evaluation["episodes"] == params.evaluation.episodes

    table = json.loads(files.summary(".json").read_text())
    sac = pd.read_csv(task_files.metrics(0) / "sac_off_tr_returns.csv", float_precision="round_trip")
    sac = sac[sac["method"] == "sac_off_tr"].sort_values("episode")["return"].to_numpy()
    row = table["conditions"]["reacher-3joints"]["0.1"]
    difference = np.array([conditions[0.1]["returns"]]) - sac[None, :]
    assert (row["vs_sac_off_tr_mean"], row["vs_sac_off_tr_low"], row["vs_sac_off_tr_high"]) == pytest.approx(
        crossed_bootstrap(difference))
    assert table["conditions"]["reacher-3joints"]["0"]["vs_clean_mean"] == 0.0
    assert "crossed bootstrap over seeds and initial states" in table["interval"]
    for suffix in (".png", ".pdf"):
        assert files.figure("reacher-3joints").with_suffix(suffix).stat().st_size > 1000
    assert "CDPC(α) − SAC-Off-TR" in (files.figure("reacher-3joints").parent / "table3.md").read_text()

    claims = pd.read_csv(project / "metrics" / "claims.csv")
    noisy = claims[claims["claim"] == "noisy_dynamics"].iloc[0]
    expected = "holds" if all(c["vs_sac_off_tr_low"] > 0 for c in table["conditions"]["reacher-3joints"].values()) \
        else "does not hold"
    assert noisy["task"] == "reacher-3joints" and noisy["verdict"] == expected
