"""The CDPC stages and the baselines end to end on the smoke profile, for a pair with 1000-step episodes.

reacher-3joints runs through `dvc repro` in test_stages.py; here halfcheetah-3legs (a
second back leg: 23-dim observation, 9 actions) runs the same notebooks stage by stage,
its episodes capped at 40 steps (data.max_episode_steps) so that it takes seconds. What runs
is every stage between the experts and the figures: the experts are untrained stand-ins (the
expert notebook runs in the reacher pipeline, halfcheetah's training in
tests/test_every_family.py), and the figure notebook, which only reads these stages' metrics,
runs in the reacher pipeline.
"""

from __future__ import annotations

import json
import math

import pandas as pd

from cdpc.envs import ENV_IDS, make_env
from cdpc.envs.pairs import task_envs
from cdpc.experts import save_expert
from conftest import run_stages

HALFCHEETAH = {
    "study": {"tasks": task_envs(["halfcheetah-3legs"])},
    # the experts' budgets are checked against study.tasks, though stand-ins replace the experts here
    "experts": {"source_steps": {"HalfCheetah-obsreward-v0": 200}, "target_steps": {"HalfCheetah-3legs-v0": 200},
                "eval_episodes": 1, "eval_every": 200, "checkpoint_every": 200},
    "data": {"transitions": 1200, "source_transitions": 400, "max_episode_steps": 40},
    "preferences": {"n_pairs": 60, "n_heldout_pairs": 10},
    "decoder": {"dcc_form": "model"},  # the learned source model; reacher's repro test uses the simulator
    "sweeps": {name: {"tasks": ["halfcheetah-3legs"]} for name in ("planner_noise", "planner_init_std")},
    "model_noise": {"tasks": ["halfcheetah-3legs"]},
    "data_sweeps": {name: {"tasks": ["halfcheetah-3legs"]} for name in ("target_size", "expert_share", "label_flips")},
}


def _stand_in_experts(project, keys) -> None:
    """Untrained SAC models where the expert stages would write theirs."""
    from stable_baselines3 import SAC

    for key in keys:
        env = make_env(ENV_IDS[key])
        save_expert(SAC("MlpPolicy", env, seed=0, device="cpu"), project / "data" / "experts" / key / "expert.zip")
        env.close()


def test_halfcheetah_3legs_runs_every_cdpc_stage(project_copy):
    project = project_copy(profile="smoke", overrides=HALFCHEETAH)
    _stand_in_experts(project, ("HalfCheetah-obsreward-v0", "HalfCheetah-3legs-v0"))
    run_stages(project, (("data_source", "HalfCheetah-obsreward-v0"), ("data_target", "HalfCheetah-3legs-v0"),
                       ("task_inputs", "halfcheetah-3legs"), ("models", "halfcheetah-3legs/0"), ("decoder", "halfcheetah-3legs/0/cdpc"),
                       ("decoder", "halfcheetah-3legs/0/no_pref"), ("evaluate", "halfcheetah-3legs/0"),
                       ("baselines", "halfcheetah-3legs/0"), ("sac_off_tr", "halfcheetah-3legs/0"),
                       ("dcc", "halfcheetah-3legs/0"), ("cmd", "halfcheetah-3legs/0"),
                       ("cat_tr", "halfcheetah-3legs/0"), ("naive_cdpc", "halfcheetah-3legs/0")))
    run = project / "data" / "cdpc" / "halfcheetah-3legs" / "seed0"
    assert (run / "models" / "source_dynamics.pt").is_file()
    assert sorted(p.name for p in (run / "decoder_cdpc" / "checkpoints").iterdir()) == [
        "decoder_00000.pt", "decoder_00000.pt.sha256", "decoder_00002.pt", "decoder_00002.pt.sha256",
        "decoder_00004.pt", "decoder_00004.pt.sha256"]  # each with the SHA-256 it is checked by on load
    evaluation = json.loads((project / "metrics" / "cdpc" / "halfcheetah-3legs" / "seed0" / "evaluate.json").read_text())
    assert evaluation["episodes"] == 2
    for method in ("cdpc", "cdpc_no_pref", "untrained_decoder", "bc", "expert", "random", "zero_action"):
        assert isinstance(evaluation["methods"][method]["return_mean"], float), method
    assert 0.0 <= evaluation["methods"]["cdpc"]["preference_accuracy"] <= 1.0
    # every baseline's results, as the figure notebook (run in the reacher pipeline) reads them
    metrics = project / "metrics" / "cdpc" / "halfcheetah-3legs" / "seed0"
    for name, methods in (("baselines", ("bc_top_10", "sac_off_rm")), ("sac_off_tr", ("sac_off_tr",)),
                          ("dcc", ("dcc", "mpc_dcc")), ("cmd", ("cmd", "mpc_cmd")), ("cat_tr", ("cat_tr", "mpc_cat_tr")),
                          ("naive_cdpc", ("naive_cdpc",))):
        results = json.loads((metrics / f"{name}.json").read_text())
        assert results["episodes"] == 2, name
        for method in methods:
            assert math.isfinite(results["methods"][method]["return_mean"]), (name, method)
        assert len(pd.read_csv(metrics / f"{name}_returns.csv")) == 2 * len(results["methods"]), name
    for decoder in ("dcc", "cmd", "cat_tr"):
        accuracy = json.loads((metrics / f"{decoder}.json").read_text())["methods"][decoder]["preference_accuracy"]
        assert 0.0 <= accuracy <= 1.0, decoder
