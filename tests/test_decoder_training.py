"""Decoder training (Eq. 5): what it learns on a toy pair, its checkpoints, resume and the firewall.

The toy: target states are source states seen through a fixed linear map (d_src 2 → d_tar 3)
with a source reward that grows with x0. Whether a decoder ranks trajectories right is then
checkable by hand, and a step of training costs milliseconds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from cdpc import config, losses
from cdpc.data import TargetDataset, make_preferences
from cdpc.data.source import SourceDataset
from cdpc.data import PaddedEpisodes
from cdpc.decoder_training import LOG_FILE, SourceSide, checkpoint_iterations, train_decoder
from cdpc.evaluate import preference_accuracy
from cdpc.models import Normalizer, StateDecoder
from conftest import section

MIX = np.array([[1.0, 0.5, -0.3], [0.2, -1.0, 0.8]])  # source (2) -> target (3)
EPISODES, STEPS = 40, 10


def toy_reward(states, actions, next_states):
    return next_states[..., 0] - 0.1 * actions.square().sum(-1)


def toy_step(states, actions):
    return states + 0.1 * torch.cat([actions, -actions], -1)[..., :2]


def _toy_source_trajectories(rng):
    drift = rng.uniform(-1, 1, size=(EPISODES, 1, 2))
    steps = drift * 0.1 + 0.02 * rng.standard_normal((EPISODES, STEPS + 1, 2))
    return np.cumsum(steps, axis=1)  # [E, T+1, 2]


@pytest.fixture(scope="module")
def toy():
    rng = np.random.default_rng(0)
    source = _toy_source_trajectories(rng)
    target = source @ MIX  # [E, T+1, 3]
    dataset = TargetDataset(
        env_id="toy", observations=target.reshape(-1, 3).astype(np.float32),
        actions=rng.uniform(-1, 1, (EPISODES * STEPS, 1)).astype(np.float32),
        terminations=np.zeros(EPISODES * STEPS, bool), truncations=np.zeros(EPISODES * STEPS, bool),
        episode_lengths=np.full(EPISODES, STEPS))
    returns = source[:, 1:, 0].sum(1)  # the true source return of each trajectory (actions 0)
    labels = make_preferences(returns, section("preferences", n_pairs=200, n_heldout_pairs=40, heldout_fraction=0.25))
    side = SourceSide(reward=toy_reward, policy=lambda s, g: torch.zeros(len(s), 1), step=toy_step,
                      state_dim=2, action_dim=1, state_normalizer=Normalizer.from_data(source.reshape(-1, 2)))
    return dataset, labels, side, source


def settings(**overrides) -> config.DecoderParams:
    """params.yaml's decoder section, smaller."""
    base = dict(iterations=60, batch_pairs=16, lr=3e-3, dcc_transitions=64, checkpoint_every=20, hidden=16)
    return section("decoder", **{**base, **overrides})


def test_padded_episodes_repeat_the_last_state():
    dataset = TargetDataset(env_id="toy", observations=np.arange(7, dtype=np.float32)[:, None],
                            actions=np.zeros((5, 1), np.float32), terminations=np.zeros(5, bool),
                            truncations=np.zeros(5, bool), episode_lengths=np.array([3, 2]))
    padded = PaddedEpisodes(dataset)
    assert padded.observations[:, :, 0].tolist() == [[0, 1, 2, 3], [4, 5, 6, 6]]
    assert padded.mask.tolist() == [[True, True, True], [True, True, False]]


def test_training_learns_the_preference_order(toy, tmp_path):
    dataset, labels, side, _ = toy
    final = train_decoder(dataset, labels.train(), side, settings(iterations=150), tmp_path, seed=0, progress=False)
    episodes = PaddedEpisodes(dataset)
    heldout = labels.heldout_pairs()
    untrained = StateDecoder.load(tmp_path / "checkpoints" / "decoder_00000.pt")
    before = preference_accuracy(untrained, episodes, heldout, toy_reward, 1, 0.99)
    after = preference_accuracy(StateDecoder.load(final), episodes, heldout, toy_reward, 1, 0.99)
    assert after >= 0.85 and after > before
    log = pd.read_csv(tmp_path / LOG_FILE)
    assert log["pref"].iloc[-20:].mean() < log["pref"].iloc[:20].mean()


def test_checkpoints_and_the_final_decoder(toy, tmp_path):
    dataset, labels, side, _ = toy
    final = train_decoder(dataset, labels.train(), side, settings(iterations=50), tmp_path, seed=0, progress=False)
    assert checkpoint_iterations(tmp_path) == [0, 20, 40, 50]
    last = torch.load(tmp_path / "checkpoints" / "decoder_00050.pt", weights_only=True)["state_dict"]
    for key, value in torch.load(final, weights_only=True)["state_dict"].items():
        assert torch.equal(value, last[key]), key
    assert len(pd.read_csv(tmp_path / LOG_FILE)) == 50


def test_a_killed_run_resumes_to_the_same_decoder(toy, tmp_path, monkeypatch):
    dataset, labels, side, _ = toy
    whole = train_decoder(dataset, labels.train(), side, settings(), tmp_path / "whole", seed=3, progress=False)

    calls = {"n": 0}
    real_total = losses.total_loss

    def dies_at_step_45(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 45:
            raise KeyboardInterrupt("killed")
        return real_total(*args, **kwargs)

    monkeypatch.setattr(losses, "total_loss", dies_at_step_45)
    with pytest.raises(KeyboardInterrupt):
        train_decoder(dataset, labels.train(), side, settings(), tmp_path / "killed", seed=3, progress=False)
    monkeypatch.setattr(losses, "total_loss", real_total)
    assert checkpoint_iterations(tmp_path / "killed") == [0, 20, 40]
    resumed = train_decoder(dataset, labels.train(), side, settings(), tmp_path / "killed", seed=3, progress=False)
    a, b = (torch.load(p, weights_only=True)["state_dict"] for p in (whole, resumed))
    for key in a:
        assert torch.equal(a[key], b[key]), key


def test_without_preferences_the_loss_has_no_pref_term(toy, tmp_path):
    dataset, labels, side, _ = toy
    s = settings(iterations=5)
    train_decoder(dataset, labels.train(), side, s, tmp_path, seed=0, use_preferences=False, progress=False)
    log = pd.read_csv(tmp_path / LOG_FILE)
    expected = s.beta_dcc * log["dcc"] + s.beta_rec * log["rec"]
    np.testing.assert_allclose(log["loss"], expected, rtol=1e-4)


def test_learned_model_form_runs_and_differs_from_simulator_form(toy, tmp_path):
    dataset, labels, side, _ = toy
    a = train_decoder(dataset, labels.train(), side, settings(iterations=5), tmp_path / "sim", seed=0, progress=False)
    b = train_decoder(dataset, labels.train(), side, settings(iterations=5, dcc_form="model"), tmp_path / "model",
                      seed=0, progress=False)
    # The toy step is differentiable, so the model form also sends gradient through φ⁻¹(s): other weights.
    wa, wb = (torch.load(p, weights_only=True)["state_dict"]["lstm.weight_ih_l0"] for p in (a, b))
    assert not torch.equal(wa, wb)


def test_the_decoder_refuses_anything_but_the_learners_view(toy, tmp_path):
    dataset, labels, side, _ = toy
    with_rewards = SourceDataset(env_id="toy", observations=dataset.observations, actions=dataset.actions,
                                 terminations=dataset.terminations, truncations=dataset.truncations,
                                 episode_lengths=dataset.episode_lengths, rewards=np.zeros(dataset.n_transitions),
                                 behaviour=np.array(["random"] * dataset.n_episodes))
    with pytest.raises(TypeError, match="TargetDataset"):
        train_decoder(with_rewards, labels.train(), side, settings(iterations=1), tmp_path, seed=0, progress=False)


@pytest.mark.parametrize("bad", [dict(dcc_form="gan"), dict(iterations=0), dict(gamma=1.5), dict(dropout=1.0),
                                 dict(hidden=0), dict(beta_dcc=-0.1)])
def test_bad_settings_are_refused(bad):
    (key, value), = bad.items()
    with pytest.raises(config.ParamsError, match=f"decoder.{key} = {value!r} is not allowed"):
        config.validate_section("decoder", {**dataclasses.asdict(section("decoder")), **bad})
