"""A method stage's result files: named in one place, written and read back."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from cdpc import methods, results
from cdpc.results import StageResults
from cdpc.study import TaskFiles


@pytest.fixture
def files(tmp_path):
    return TaskFiles(tmp_path, "reacher-3joints")


def test_write_and_read_back(files):
    returns = {"dcc": np.array([-1.0, -3.0]), "mpc_dcc": np.array([-2.0, -2.0])}
    curve = pd.DataFrame({"method": ["mpc_dcc"] * 2, "iteration": [0, 4], "return_mean": [-9.0, -2.0]})
    stage = StageResults(files, 1, "dcc")
    metrics = stage.write(returns, episodes=2, curve=curve, per_method={"preference_accuracy": {"dcc": 0.75}},
                          final_dynamics_loss=0.5)
    assert stage.metrics_path == files.metrics(1) / "dcc.json"
    assert json.loads(stage.metrics_path.read_text()) == metrics == stage.read_metrics()
    assert list(metrics) == ["task", "seed", "episodes", "final_dynamics_loss", "methods"]
    assert metrics["methods"]["dcc"] == {"return_mean": -2.0, "return_std": 1.0, "preference_accuracy": 0.75}
    assert stage.read_returns().to_dict("records")[:2] == [{"method": "dcc", "episode": 0, "return": -1.0},
                                                           {"method": "dcc", "episode": 1, "return": -3.0}]
    pd.testing.assert_frame_equal(stage.read_curve(), curve)
    assert stage.models_dir == files.run(1) / "dcc" and stage.exists()


def test_outside_a_stage_results_go_to_scratch(files, monkeypatch):
    # exploring in JupyterLab must never touch a tracked result (cdpc.paths.output_root)
    monkeypatch.delenv("CDPC_STAGE")
    stage = StageResults(files, 0, "baselines")
    stage.write({"bc": np.array([1.0])}, episodes=1)
    assert not stage.exists() and not (files.root / "metrics").exists()
    scratch = StageResults(TaskFiles(files.root / "scratch", files.task), 0, "baselines")
    assert scratch.read_metrics()["methods"]["bc"]["return_mean"] == 1.0
    assert files.outputs.decoder(0, "cdpc") == files.root / "scratch" / files.decoder(0, "cdpc").relative_to(files.root)
    monkeypatch.setenv("CDPC_STAGE", "baselines@reacher-3joints-0")
    assert files.outputs == files


def test_every_stage_is_named_and_its_curve_checked(files):
    with pytest.raises(ValueError, match="stage must be one of evaluate, baselines"):
        StageResults(files, 0, "naive")
    with pytest.raises(ValueError, match="has no validation curve"):
        StageResults(files, 0, "baselines").write({"bc_top_10": np.zeros(1)}, episodes=1, curve=pd.DataFrame())
    with pytest.raises(ValueError, match="has validation curve"):
        StageResults(files, 0, "cat_tr").write({"cat_tr": np.zeros(1)}, episodes=1)
    assert set(results.CURVES) <= set(results.STAGES)


def test_the_method_table_names_every_decoder_curve_and_planner():
    assert list(methods.decoders()) == ["cdpc", "cdpc_no_pref", "untrained_decoder", "dcc", "cmd", "cat_tr"]
    assert list(methods.decoder_curves()) == ["cdpc", "mpc_dcc", "mpc_cmd", "mpc_cat_tr"]
    assert [methods.planner_method(p) for p in ("random_shooting", "cem", "mppi")] == ["cdpc", "cdpc_cem", "cdpc_mppi"]
    assert methods.method_label("not_a_method") == "not_a_method" and methods.method_color("x", "#777") == "#777"
