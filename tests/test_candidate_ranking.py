"""The decoder on what the planner asks (cdpc.candidate_ranking) and its two stages."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cdpc import candidate_ranking
from cdpc.envs import make_env
from cdpc.study import CandidateRankingFiles


def test_a_window_from_a_set_state_is_the_episode_itself():
    """Running a candidate from an observation equals the env going on from there."""
    env, probe = make_env("cdpc/Reacher-3joints-v0"), make_env("cdpc/Reacher-3joints-v0")
    probe.reset(seed=0)
    observation, _ = env.reset(seed=4)
    for _ in range(5):  # a state inside an episode, not its start
        observation = env.step(env.action_space.sample())[0]
    actions = np.random.default_rng(0).uniform(-1, 1, size=(3, 6, 3))
    returns, states, mask = candidate_ranking.window_outcomes(probe, observation, actions)
    assert mask.all()  # Reacher has no terminal states
    snapshot = env.unwrapped.data.qpos.copy(), env.unwrapped.data.qvel.copy()
    for i in range(3):
        env.unwrapped.set_state(*snapshot)
        expected = [env.unwrapped.step(a) for a in actions[i]]
        assert returns[i] == pytest.approx(sum(r for _, r, *_ in expected), abs=1e-9)
        np.testing.assert_allclose(states[i, 1:], np.stack([o for o, *_ in expected]), atol=1e-9)
    np.testing.assert_allclose(states[:, 0], np.broadcast_to(observation, (3, len(observation))), atol=1e-12)


def test_rank_correlation_of_nothing_to_rank_is_nan():
    assert np.isnan(candidate_ranking.spearman(np.ones(4), np.arange(4.0)))
    assert candidate_ranking.spearman(np.arange(4.0), np.arange(4.0) ** 3) == pytest.approx(1.0)
    assert candidate_ranking.spearman(np.arange(4.0), -np.arange(4.0)) == pytest.approx(-1.0)


def test_the_summary_shares_the_best_gain():
    import pandas as pd

    states = pd.DataFrame({"imagined": [0.2, 0.4], "real": [0.5, 0.7], "pick_gain": [0.1, 0.2], "best_gain": [0.3, 0.3]})
    summary = candidate_ranking.summarise(states)
    assert summary["gain_share"] == pytest.approx(0.5) and summary["states"] == 2
    assert summary["imagined"] == pytest.approx(0.3) and summary["real"] == pytest.approx(0.6)


def test_only_random_shooting_keeps_its_candidates():
    class Agent:
        planner = object()

    with pytest.raises(ValueError, match="must plan by random shooting, got object"):
        candidate_ranking.visited_states_ranking(Agent(), None, "cdpc/Reacher-3joints-v0", 1, None, 2)


def test_every_decoder_is_ranked_at_the_states_it_visits(smoke_pipeline):
    """The smoke pipeline's run (seed 0, validation episodes) and its figure."""
    from cdpc import config

    project = smoke_pipeline.root
    params = config.load(project / "params.yaml")
    files = CandidateRankingFiles(project, "reacher-3joints")
    run = json.loads(files.run(0, ".json").read_text())
    assert set(run["decoders"]) == {"cdpc", "cdpc_no_pref", "untrained_decoder", "dcc", "cmd", "cat_tr"}
    states = __import__("pandas").read_csv(files.run(0, ".csv"))
    steps = params.data.max_episode_steps or 50
    for method, summary in run["decoders"].items():
        rows = states[states["method"] == method]
        assert len(rows) == summary["states"] == params.evaluation.validation_episodes * steps
        assert 0.0 <= summary["preference_accuracy"] <= 1.0
        assert summary["best_gain"] >= summary["pick_gain"] and summary["best_gain"] > 0
        assert (rows["best_gain"] >= rows["pick_gain"] - 1e-12).all()
    summary = json.loads(files.summary(".json").read_text())
    assert set(summary["decoders"]["cdpc"]) == {"imagined", "real", "gain_share", "preference_accuracy"}
    assert "one seed" in summary["interval"]
    for suffix in (".png", ".pdf"):
        assert files.figure.with_suffix(suffix).stat().st_size > 1000
