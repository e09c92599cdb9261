"""CAT-TR: the policy's structure, frozen π_src, checkpoints, determinism and resume (tiny runs)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from stable_baselines3 import SAC

from cdpc import config
from cdpc.baselines.cat_tr import cat_policy, checkpoint_iterations, checkpoint_path, ppo_timesteps, train_cat
from cdpc.envs import make_env, pair
from cdpc.evaluate import episode_returns
from cdpc.experts import load_expert, policy_actions, save_expert
from cdpc.models.state_map import MLPMap
from conftest import section

PAIR = pair("reacher-3joints")
EPISODE = 20  # mid-rollout episode ends (64 % 20 != 0), so resume must restore a running episode


def tiny(**overrides) -> config.CATParams:
    """params.yaml's cat_tr section, tiny."""
    base = dict(timesteps=128, n_steps=64, n_epochs=2, batch_size=32, checkpoint_every=64, normalizer_steps=50)
    return section("cat_tr", **{**base, **overrides})


@pytest.fixture(scope="module")
def source_expert(tmp_path_factory):
    """An untrained SB3 SAC on the source env (small nets), saved like an expert."""
    env = make_env(PAIR.source_id)
    sac = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, buffer_size=100, seed=0, device="cpu")
    path = tmp_path_factory.mktemp("expert") / "expert.zip"
    save_expert(sac, path)
    env.close()
    return path


def run(source_expert, out_dir, seed=1, **overrides):
    return train_cat(PAIR.target_id, source_expert, tiny(**overrides), seed=seed, out_dir=out_dir,
                     max_episode_steps=EPISODE, progress=False)


def state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def observations(n: int = 8) -> np.ndarray:
    env = make_env(PAIR.target_id)
    obs = [env.reset(seed=100 + i)[0] for i in range(n)]
    env.close()
    return np.stack(obs).astype(np.float32)


def test_mean_action_is_mapped_source_action(source_expert, tmp_path):
    result = run(source_expert, tmp_path)
    policy = result.model.policy
    sac = load_expert(source_expert, device="cpu")
    obs = torch.as_tensor(observations())
    with torch.no_grad():
        decoded = policy.state_encoder(obs)
        # the frozen copy in the policy is π_src's deterministic actor
        torch.testing.assert_close(policy.source_actor(decoded),
                                   policy_actions(sac, decoded, deterministic=True), rtol=0, atol=1e-6)
        expected = policy.action_encoder(policy_actions(sac, decoded, deterministic=True))
        mean = policy.mean_actions(obs)
    torch.testing.assert_close(mean, expected, rtol=0, atol=1e-6)
    assert mean.shape == (len(obs), PAIR.target_act_dim)
    low, high = (torch.as_tensor(x) for x in (result.model.action_space.low, result.model.action_space.high))
    assert (mean >= low).all() and (mean <= high).all()
    # cat_policy: deterministic = the mean, for one obs and for a batch
    act = cat_policy(result.model)
    np.testing.assert_allclose(act(obs.numpy()), mean.numpy(), atol=1e-6)
    assert act(obs[0].numpy()).shape == (PAIR.target_act_dim,)
    returns = episode_returns(act, PAIR.target_id, 2, max_episode_steps=10)
    assert returns.shape == (2,) and np.isfinite(returns).all()
    # π_src is not in the optimiser, G and H are
    optimised = {id(p) for group in policy.optimizer.param_groups for p in group["params"]}
    assert not any(id(p) in optimised for p in policy.source_actor.parameters())
    assert all(id(p) in optimised for p in policy.state_encoder.parameters())
    assert all(id(p) in optimised for p in policy.action_encoder.parameters())
    assert result.interactions == 128 + 50


def test_source_frozen_encoders_learn_and_resume_is_identical(source_expert, tmp_path):
    sac = load_expert(source_expert, device="cpu")
    actor = sac.policy.actor
    # one run of 3 rollouts in one go
    full = run(source_expert, tmp_path / "full", timesteps=192)
    # the same run in two sessions: 2 rollouts, then extended to 3 from the checkpoint
    part = run(source_expert, tmp_path / "part", timesteps=128)
    after_two = state(part.model.policy)
    resumed = run(source_expert, tmp_path / "part", timesteps=192)
    assert resumed.resumed_from == 128
    # π_src's weights never change
    src = resumed.model.policy.source_actor
    for name, param in [*actor.latent_pi.named_parameters(prefix="latent_pi"), *actor.mu.named_parameters(prefix="mu")]:
        assert torch.equal(dict(src.named_parameters())[name], param.detach())
        assert not dict(src.named_parameters())[name].requires_grad
    # G and H (and the log-std) do change
    final = state(resumed.model.policy)
    g0 = MLPMap.load(checkpoint_path(tmp_path / "full", 0))
    assert any(not torch.equal(v, g0.state_dict()[k]) for k, v in full.state_encoder.state_dict().items())
    for prefix in ("mlp_extractor.action_encoder.net", "mlp_extractor.state_encoder.net", "log_std"):
        keys = [k for k in final if k.startswith(prefix)]
        assert keys and any(not torch.equal(final[k], after_two[k]) for k in keys), prefix
    # bit-identical to the uninterrupted run: weights (incl. optimiser state) and the log
    assert_same_state(state(full.model.policy), final)
    opt_a, opt_b = full.model.policy.optimizer.state_dict(), resumed.model.policy.optimizer.state_dict()
    for key in opt_a["state"]:
        for name, value in opt_a["state"][key].items():
            assert torch.equal(torch.as_tensor(value), torch.as_tensor(opt_b["state"][key][name])), (key, name)
    columns = ["timesteps", "return_mean", "episodes", "window_return_mean"]
    pd.testing.assert_frame_equal(full.log[columns], resumed.log[columns])
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "part" / "training_log.csv")[columns], resumed.log[columns])
    assert list(resumed.log["timesteps"]) == [64, 128, 192]
    # a finished run reruns without training
    again = run(source_expert, tmp_path / "part", timesteps=192)
    assert again.resumed_from == 192
    assert_same_state(state(again.model.policy), final)


def test_resume_after_a_kill_matches(source_expert, tmp_path, monkeypatch):
    full = run(source_expert, tmp_path / "full", timesteps=192)
    import cdpc.baselines.cat_tr as cat

    original = cat.PPO.learn
    calls = {"n": 0}

    def dying_learn(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:  # killed during the second chunk, after the checkpoint at 64
            original(self, 32, reset_num_timesteps=False)  # some progress that is lost
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cat.PPO, "learn", dying_learn)
    with pytest.raises(KeyboardInterrupt):
        run(source_expert, tmp_path / "killed", timesteps=192)
    monkeypatch.setattr(cat.PPO, "learn", original)
    assert checkpoint_iterations(tmp_path / "killed") == [0, 64]
    resumed = run(source_expert, tmp_path / "killed", timesteps=192)
    assert resumed.resumed_from == 64
    assert_same_state(state(full.model.policy), state(resumed.model.policy))
    # every file of the folder (the checkpoint's state pickle, its env and RNG state included)
    assert folder_bytes(tmp_path / "killed") == folder_bytes(tmp_path / "full")


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {str(path.relative_to(folder)): path.read_bytes() for path in sorted(folder.rglob("*")) if path.is_file()}


def test_the_folder_is_byte_identical_in_another_process_and_place(source_expert, tmp_path):
    """No timings, no per-process keys, no paths: DVC sees the same hash wherever it reruns."""
    run(source_expert, tmp_path / "here")
    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
              f"from pathlib import Path; from test_baselines_cat_tr import run; "
              f"run(Path({str(source_expert)!r}), Path({str(tmp_path / 'elsewhere' / 'deeper')!r}))")
    subprocess.run([sys.executable, "-c", script], check=True, cwd=tmp_path)
    assert folder_bytes(tmp_path / "here") == folder_bytes(tmp_path / "elsewhere" / "deeper")


def test_checkpoints_at_the_right_timesteps(source_expert, tmp_path):
    result = run(source_expert, tmp_path, timesteps=150, checkpoint_every=128)  # rounded up to 192
    assert checkpoint_iterations(tmp_path) == [0, 128, 192]
    assert result.interactions == 192 + 50
    for step in (0, 128, 192):
        decoder = MLPMap.load(checkpoint_path(tmp_path, step))
        assert (decoder.target_dim, decoder.source_dim) == (PAIR.target_obs_dim, PAIR.source_obs_dim)
        out = decoder(torch.zeros(2, 5, PAIR.target_obs_dim))
        assert out.shape == (2, 5, PAIR.source_obs_dim)
    final = MLPMap.load(tmp_path / "state_encoder.pt")
    assert_same_state(state(final), state(MLPMap.load(checkpoint_path(tmp_path, 192))))
    assert_same_state(state(final), state(result.state_encoder))
    assert not result.state_encoder.training
    # the normaliser statistics from the random rollout are inside the checkpoint
    assert not torch.equal(final.in_normalizer.std, torch.ones(PAIR.target_obs_dim))
    assert (tmp_path / "ppo.zip").is_file()
    log = pd.read_csv(tmp_path / "training_log.csv")
    assert list(log["timesteps"]) == [64, 128, 192]


def test_deterministic_for_a_seed(source_expert, tmp_path):
    a = run(source_expert, tmp_path / "a")
    b = run(source_expert, tmp_path / "b")
    c = run(source_expert, tmp_path / "c", seed=2)
    assert_same_state(state(a.model.policy), state(b.model.policy))
    columns = ["timesteps", "return_mean", "episodes", "window_return_mean"]
    pd.testing.assert_frame_equal(a.log[columns], b.log[columns])
    assert any(not torch.equal(v, state(c.model.policy)[k]) for k, v in state(a.model.policy).items())


def test_training_never_resets_to_an_evaluation_initial_state(source_expert, tmp_path, monkeypatch):
    import cdpc.baselines.cat_tr as cat
    from cdpc.evaluate import EVALUATION_SEED, VALIDATION_SEED
    from conftest import record_resets

    seeds = record_resets(monkeypatch, cat)
    run(source_expert, tmp_path, seed=1, timesteps=192)  # 10 episodes of 20 steps, resumed once below
    run(source_expert, tmp_path, seed=1, timesteps=256)
    given = [s for s in seeds if s is not None]
    assert cat.training_reset_seed(1) in given
    protocol = [*range(EVALUATION_SEED, EVALUATION_SEED + 10_000), *range(VALIDATION_SEED, VALIDATION_SEED + 10_000)]
    assert not set(given) & set(protocol), sorted(set(given) & set(protocol))


def test_other_settings_in_the_same_folder_raise(source_expert, tmp_path):
    run(source_expert, tmp_path)
    before = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    with pytest.raises(ValueError, match="seed"):
        run(source_expert, tmp_path, seed=5)
    with pytest.raises(ValueError, match="settings"):
        run(source_expert, tmp_path, n_epochs=3)
    other = SAC("MlpPolicy", make_env(PAIR.source_id), policy_kwargs={"net_arch": [16, 16]}, buffer_size=100,
                seed=7, device="cpu")
    save_expert(other, tmp_path / "other.zip")
    with pytest.raises(ValueError, match="source_actor_sha256"):
        run(tmp_path / "other.zip", tmp_path)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == before


@pytest.mark.parametrize("field, value", [
    ("timesteps", 0), ("n_steps", 0), ("n_epochs", -1), ("batch_size", 1000), ("learning_rate", 0.0),
    ("clip_range", 0.0), ("gamma", 1.5), ("gae_lambda", -0.1), ("encoder_hidden", []), ("value_hidden", [0]),
    ("checkpoint_every", 100), ("normalizer_steps", -1), ("timesteps", 1.5), ("log_std_init", math.inf),
])
def test_bad_settings_name_the_field(field, value):
    """The notebook's validation of the cat_tr section: its rules and the checks across its keys."""
    with pytest.raises(config.ParamsError, match=f"cat_tr.{field} = "):
        config.validate_section("cat_tr", {**dataclasses.asdict(tiny()), field: value})


def test_ppo_timesteps_are_whole_rollouts():
    assert ppo_timesteps(tiny(timesteps=2_000_000, n_steps=2048)) == 2_000_896  # 2e6 rounded up to rollouts of 2048
    assert ppo_timesteps(tiny(timesteps=128)) == 128
