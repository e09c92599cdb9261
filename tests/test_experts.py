"""SAC experts: files written, learning curve, resumption after a kill, determinism, errors.

Runs are tiny (a few hundred Reacher-3joints steps, small buffer) so the whole file stays
fast on a busy 2-core machine; they test the machinery, not the expert's quality.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cdpc.experts import (
    ExpertReport,
    SACSettings,
    evaluate_returns,
    expert_policy,
    load_expert,
    train_expert,
)

ENV = "cdpc/Reacher-3joints-v0"  # 50-step episodes, fast
TINY = SACSettings(batch_size=32, net_arch=(32, 32), buffer_size=2_000, learning_starts=100)


def train(out_dir: Path, total_steps: int, *, sac: SACSettings = TINY, seed: int = 0, **kw) -> ExpertReport:
    options = dict(eval_every=100, eval_episodes=2, checkpoint_every=100, progress=False)
    options.update(kw)
    return train_expert(ENV, total_steps, out_dir, sac=sac, seed=seed, **options)


def read_curve(out_dir: Path) -> list[dict[str, float]]:
    with open(out_dir / "learning_curve.csv") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def test_settings_round_trip_and_paper_defaults():
    settings = SACSettings()
    assert (settings.batch_size, settings.learning_rate, settings.net_arch) == (128, 3e-4, (256, 256))
    restored = SACSettings.from_dict(json.loads(json.dumps(settings.to_dict())))
    assert restored == settings
    with pytest.raises(ValueError, match="unknown SACSettings keys"):
        SACSettings.from_dict({"batch": 3})
    with pytest.raises(ValueError, match="batch_size"):
        SACSettings(batch_size=0)


@pytest.fixture(scope="module")
def fresh_run(tmp_path_factory):
    """One 200-step run shared by the tests that only read its outputs."""
    out_dir = tmp_path_factory.mktemp("fresh")
    return out_dir, train(out_dir, 200)


def test_files_curve_and_report(fresh_run):
    out_dir, report = fresh_run
    assert (out_dir / "expert.zip").is_file()
    state = json.loads((out_dir / "checkpoint" / "state.json").read_text())
    assert state["steps"] == 200 and state["env_id"] == ENV and state["seed"] == 0
    assert SACSettings.from_dict(state["sac"]) == TINY
    assert sorted(p.name for p in (out_dir / "checkpoint").iterdir()) == [
        "model_200.zip", "replay_buffer_200.pkl", "state.json"]  # older checkpoints cleaned up

    curve = read_curve(out_dir)
    assert list(curve[0]) == ["step", "return_mean", "return_std", "wall_seconds"]
    assert [row["step"] for row in curve] == [100, 200]
    assert curve[-1]["return_mean"] == pytest.approx(report.return_mean)
    assert all(np.isfinite(row["return_mean"]) and row["return_mean"] < 0 for row in curve)  # Reacher costs
    assert curve[0]["wall_seconds"] <= curve[1]["wall_seconds"]

    assert report.steps == 200 and report.resumed_from_step == 0 and report.env_id == ENV
    assert report.train_seconds > 0
    assert set(report.to_dict()) == {"env_id", "steps", "return_mean", "return_std",
                                     "train_seconds", "resumed_from_step"}


def test_loaded_expert_reproduces_final_evaluation(fresh_run):
    from cdpc.experts import EVAL_SEED_OFFSET

    out_dir, report = fresh_run
    model = load_expert(out_dir / "expert.zip", device="cpu")
    returns = evaluate_returns(expert_policy(model, deterministic=True), ENV, episodes=2,
                               seed=0 + EVAL_SEED_OFFSET)
    assert returns.shape == (2,)
    assert returns.mean() == pytest.approx(report.return_mean)


def test_stochastic_policy_is_seeded_and_in_bounds(fresh_run):
    out_dir, _ = fresh_run
    model = load_expert(out_dir / "expert.zip", device="cpu")
    obs = np.stack([model.observation_space.sample() for _ in range(5)]).astype(np.float64) * 0.1
    first = expert_policy(model, deterministic=False, seed=3)(obs)
    again = expert_policy(model, deterministic=False, seed=3)(obs)
    other = expert_policy(model, deterministic=False, seed=4)(obs)
    mean = expert_policy(model, deterministic=True)(obs)
    assert first.shape == mean.shape == (5, 3)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other) and not np.allclose(first, mean)
    assert np.all(np.abs(first) <= 1.0)
    single = expert_policy(model, deterministic=False, seed=3)(obs[0])
    assert single.shape == (3,)
    # A batch of 5 and a single obs may take different float32 matmul kernels: equal to round-off.
    np.testing.assert_allclose(single, first[0], rtol=1e-5, atol=1e-6)


def test_resumes_after_a_kill(tmp_path):
    # A first session that stops at 100 steps stands in for a stage killed there.
    first = train(tmp_path, 100, checkpoint_every=100)
    assert first.resumed_from_step == 0
    second = train(tmp_path, 200, checkpoint_every=100, progress=True)  # the bar path too
    assert second.resumed_from_step == 100 and second.steps == 200
    assert [row["step"] for row in read_curve(tmp_path)] == [100, 200]
    assert second.train_seconds > first.train_seconds
    state = json.loads((tmp_path / "checkpoint" / "state.json").read_text())
    assert state["steps"] == 200 and len(state["curve"]) == 2


def test_other_settings_start_over(tmp_path):
    train(tmp_path, 100)
    with pytest.warns(UserWarning, match="another seed"):
        report = train(tmp_path, 100, seed=1)
    assert report.resumed_from_step == 0
    assert [row["step"] for row in read_curve(tmp_path)] == [100]  # the old curve is replaced


def test_same_seed_same_result(tmp_path, fresh_run):
    _, reference = fresh_run
    again = train(tmp_path, 200)
    assert again.return_mean == reference.return_mean
    assert again.return_std == reference.return_std


def test_bad_arguments_fail_before_training(tmp_path):
    for name in ("eval_every", "eval_episodes", "checkpoint_every"):
        with pytest.raises(ValueError, match=name):
            train(tmp_path, 100, **{name: 0})
    with pytest.raises(ValueError, match="total_steps"):
        train(tmp_path, -5)
    with pytest.raises(KeyError):
        train_expert("cdpc/NoSuchEnv-v0", 100, tmp_path, sac=TINY, seed=0, eval_every=50,
                     eval_episodes=1, checkpoint_every=50, progress=False)
    with pytest.raises(ValueError, match="episodes"):
        evaluate_returns(lambda obs: np.zeros(3), ENV, episodes=0, seed=0)
    assert not any(tmp_path.iterdir())  # nothing written


def test_corrupt_checkpoint_is_named(tmp_path):
    train(tmp_path, 100)
    model_file = tmp_path / "checkpoint" / "model_100.zip"
    model_file.write_bytes(model_file.read_bytes()[:100])  # truncated, as by a full disk
    with pytest.raises(RuntimeError, match="model_100.zip.*Delete the folder"):
        train(tmp_path, 200)
    (tmp_path / "checkpoint" / "state.json").write_text("{not json")
    with pytest.raises(RuntimeError, match="state.json"):
        train(tmp_path, 200)


def test_checkpoint_ahead_of_total_steps_is_an_error(tmp_path):
    train(tmp_path, 200)
    with pytest.raises(ValueError, match="more than total_steps"):
        train(tmp_path, 100)


def test_load_expert_missing_or_corrupt(tmp_path):
    with pytest.raises(FileNotFoundError, match="expert.zip"):
        load_expert(tmp_path / "expert.zip")
    (tmp_path / "expert.zip").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(RuntimeError, match="expert.zip"):
        load_expert(tmp_path / "expert.zip")


def test_resumed_run_is_reproducible(tmp_path):
    import shutil

    train(tmp_path / "a", 100)
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    first, second = train(tmp_path / "a", 200), train(tmp_path / "b", 200)
    assert first.resumed_from_step == second.resumed_from_step == 100
    assert first.return_mean == second.return_mean


def test_rerun_after_completion_only_rewrites_expert(tmp_path):
    done = train(tmp_path, 100)
    (tmp_path / "expert.zip").unlink()  # as if killed between the last checkpoint and expert.zip
    again = train(tmp_path, 100)
    assert again.resumed_from_step == 100 and again.return_mean == done.return_mean
    assert (tmp_path / "expert.zip").is_file()
    assert [row["step"] for row in read_curve(tmp_path)] == [100]


def test_checkpoint_keeps_only_filled_buffer_rows(tmp_path):
    from stable_baselines3 import SAC

    from cdpc.envs import make_env
    from cdpc.experts import _load_checkpoint

    train(tmp_path, 100)
    ckpt = tmp_path / "checkpoint"
    assert (ckpt / "replay_buffer_100.pkl").stat().st_size < 100_000  # 100 rows, not 2000
    state = json.loads((ckpt / "state.json").read_text())
    model = _load_checkpoint(ckpt, state, make_env(ENV), "cpu")
    buffer = model.replay_buffer
    assert isinstance(model, SAC) and buffer.pos == 100 and not buffer.full
    assert buffer.observations.shape[0] == buffer.actions.shape[0] == TINY.buffer_size
    assert np.any(buffer.observations[99]) and not np.any(buffer.observations[100:])
