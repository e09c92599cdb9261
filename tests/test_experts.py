"""SAC experts: files written, learning curve, resumption after a kill, determinism, errors.

Runs are tiny (a few hundred Reacher-3joints steps, small buffer) so the whole file stays
fast on a busy 2-core machine; they test the machinery, not the expert's quality.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cdpc import config
from cdpc.experts import (
    ExpertReport,
    evaluate_returns,
    expert_policy,
    load_expert,
    train_expert,
)
from conftest import section

ENV = "cdpc/Reacher-3joints-v0"  # 50-step episodes, fast
TINY = section("experts.sac", batch_size=32, net_arch=[32, 32], buffer_size=2_000, learning_starts=100)


def train(out_dir: Path, total_steps: int, *, sac: config.SACParams = TINY, seed: int = 0, **kw) -> ExpertReport:
    options = dict(eval_every=100, eval_episodes=2, checkpoint_every=100, progress=False)
    options.update(kw)
    return train_expert(ENV, total_steps, out_dir, sac=sac, seed=seed, **options)


def read_curve(out_dir: Path) -> list[dict[str, float]]:
    with open(out_dir / "learning_curve.csv") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def test_params_hold_the_papers_settings():
    settings = section("experts.sac")
    assert (settings.batch_size, settings.learning_rate, settings.net_arch) == (128, 3e-4, [256, 256])
    with pytest.raises(config.ParamsError, match="experts.sac.batch_size = 0"):
        config.validate_section("experts", {"sac": {**dataclasses.asdict(settings), "batch_size": 0}}, partial=True)


@pytest.fixture(scope="module")
def fresh_run(tmp_path_factory):
    """One 200-step run shared by the tests that only read its outputs."""
    out_dir = tmp_path_factory.mktemp("fresh")
    return out_dir, train(out_dir, 200)


def only_checkpoint(out_dir: Path) -> Path:
    """The one identity folder under out_dir/checkpoint (the default work_dir)."""
    (folder,) = (out_dir / "checkpoint").iterdir()
    return folder


def test_files_curve_and_report(fresh_run):
    out_dir, report = fresh_run
    assert (out_dir / "expert.zip").is_file() and (out_dir / "expert.zip.sha256").is_file()
    ckpt = only_checkpoint(out_dir)
    state = json.loads((ckpt / "state.json").read_text())
    assert state["steps"] == 200 and state["identity"]["env_id"] == ENV and state["identity"]["seed"] == 0
    assert state["identity"]["sac"] == dataclasses.asdict(TINY)
    assert sorted(p.name for p in ckpt.iterdir() if p.is_file()) == [
        "model_200.zip", "model_200.zip.sha256", "replay_buffer_200.pkl", "replay_buffer_200.pkl.sha256",
        "state.json"]  # older checkpoints cleaned up
    assert sorted(p.name for p in (ckpt / "finished" / "200").iterdir()) == [
        "expert.zip", "expert.zip.sha256", "learning_curve.csv"]

    curve = read_curve(out_dir)
    assert list(curve[0]) == ["step", "return_mean", "return_std"]  # no timings: the bytes are the run's
    assert [row["step"] for row in curve] == [100, 200]
    assert curve[-1]["return_mean"] == pytest.approx(report.return_mean)
    assert all(np.isfinite(row["return_mean"]) and row["return_mean"] < 0 for row in curve)  # Reacher costs

    assert report.steps == 200 and report.resumed_from_step == 0 and report.env_id == ENV
    assert set(report.to_dict()) == {"env_id", "steps", "return_mean", "return_std", "resumed_from_step"}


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


def digests(folder: Path) -> dict[str, str]:
    import hashlib

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir() if p.is_file()}


def test_a_killed_run_resumes_to_the_same_bytes(tmp_path, fresh_run, monkeypatch):
    """Killed after the step-100 checkpoint, mid-way to 200: the resumed expert is byte-identical."""
    from stable_baselines3 import SAC

    reference, _ = fresh_run
    learn, calls = SAC.learn, []

    def killed_in_the_second_chunk(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            learn(self, 50, reset_num_timesteps=False)  # some progress that is lost
            raise KeyboardInterrupt
        return learn(self, *args, **kwargs)

    monkeypatch.setattr(SAC, "learn", killed_in_the_second_chunk)
    with pytest.raises(KeyboardInterrupt):
        train(tmp_path, 200)
    monkeypatch.setattr(SAC, "learn", learn)
    assert not (tmp_path / "expert.zip").exists()
    resumed = train(tmp_path, 200, progress=True)  # the bar path too
    assert resumed.resumed_from_step == 100 and resumed.steps == 200
    assert digests(tmp_path) == digests(reference)  # expert.zip, its hash, the curve


def test_a_rerun_gives_the_same_bytes(tmp_path, fresh_run):
    reference, report = fresh_run
    again = train(tmp_path, 200)
    assert again.return_mean == report.return_mean and digests(tmp_path) == digests(reference)


def test_the_zip_holds_no_memory_address(fresh_run):
    """SB3 writes reprs like "<function SACPolicy.forward at 0x7f...>" into "data": their
    addresses differ in every process, so a rerun in another one would change the bytes."""
    import zipfile

    reference, _ = fresh_run
    with zipfile.ZipFile(reference / "expert.zip") as archive:
        data = archive.read("data")
    assert b"<function SACPolicy.forward" in data and b" at 0x" not in data
    assert load_expert(reference / "expert.zip").policy is not None  # SB3 loads the pickles, not the reprs


def test_other_settings_keep_their_own_checkpoints(tmp_path, fresh_run):
    """A profile switch and back: the first settings' run is published again, not retrained."""
    reference, _ = fresh_run
    train(tmp_path, 100, seed=1)
    assert len(list((tmp_path / "checkpoint").iterdir())) == 1
    back = train(tmp_path, 100)  # seed 0: a folder of its own
    assert back.resumed_from_step == 0 and len(list((tmp_path / "checkpoint").iterdir())) == 2
    longer = train(tmp_path, 200)  # goes on from seed 0's step-100 checkpoint
    assert longer.resumed_from_step == 100 and digests(tmp_path) == digests(reference)
    shorter = train(tmp_path, 100)  # its finished run is kept: published, not retrained
    assert shorter.resumed_from_step == 100
    assert [row["step"] for row in read_curve(tmp_path)] == [100]


def test_training_never_resets_to_an_evaluation_initial_state(tmp_path, monkeypatch):
    """Every reset seed of the training env lies outside the evaluation and validation ranges."""
    import cdpc.experts as experts
    from cdpc.evaluate import EVALUATION_SEED, VALIDATION_SEED
    from conftest import record_resets

    seeds = record_resets(monkeypatch, experts)
    train(tmp_path, 200)
    training = [s for s in seeds if s is not None and s >= experts.TRAINING_RESET_SEED_BASE]
    assert training == [experts.training_reset_seed(0, 0), experts.training_reset_seed(0, 100)]
    protocol = {*range(EVALUATION_SEED, EVALUATION_SEED + 10_000), *range(VALIDATION_SEED, VALIDATION_SEED + 10_000)}
    given = {s for s in seeds if s is not None}
    assert not given & protocol, sorted(given & protocol)
    assert given - set(training) == {experts.EVAL_SEED_OFFSET + i for i in range(2)}  # the curve's episodes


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
    ckpt = only_checkpoint(tmp_path)
    model_file = ckpt / "model_100.zip"
    data = bytearray(model_file.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte: caught by the content hash
    model_file.write_bytes(bytes(data))
    with pytest.raises(RuntimeError, match="model_100.zip.*Delete the folder"):
        train(tmp_path, 200)
    (ckpt / "state.json").write_text("{not json")
    with pytest.raises(RuntimeError, match="state.json"):
        train(tmp_path, 200)


def test_checkpoint_ahead_of_total_steps_starts_over(tmp_path):
    train(tmp_path, 200)
    shutil.rmtree(only_checkpoint(tmp_path) / "finished")
    report = train(tmp_path, 100)
    assert report.resumed_from_step == 0 and [row["step"] for row in read_curve(tmp_path)] == [100]


def test_load_expert_missing_or_corrupt(tmp_path):
    with pytest.raises(FileNotFoundError, match="expert.zip"):
        load_expert(tmp_path / "expert.zip")
    (tmp_path / "expert.zip").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(RuntimeError, match="expert.zip"):  # no recorded hash
        load_expert(tmp_path / "expert.zip")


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
    from cdpc.sb3_resume import load_sac_checkpoint

    train(tmp_path, 100)
    ckpt = only_checkpoint(tmp_path)
    assert (ckpt / "replay_buffer_100.pkl").stat().st_size < 100_000  # 100 rows, not 2000
    state = json.loads((ckpt / "state.json").read_text())
    model = load_sac_checkpoint(ckpt, "state.json", state, make_env(ENV), "cpu", "hint")
    buffer = model.replay_buffer
    assert isinstance(model, SAC) and buffer.pos == 100 and not buffer.full
    assert buffer.observations.shape[0] == buffer.actions.shape[0] == TINY.buffer_size
    assert np.any(buffer.observations[99]) and not np.any(buffer.observations[100:])
