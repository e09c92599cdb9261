"""The naive action-encoder baseline (App. B, Fig. 12): its loss, what ψ learns, checkpoints, the policy.

Synthetic on purpose: small source datasets built in memory, a reward model and maps whose
weights are set by hand where the answer must be computed by hand, and a tiny untrained SAC
for π_src. The file runs in seconds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch

from cdpc import config, losses
from cdpc.baselines import RewardModel
from cdpc.baselines.naive_cdpc import (
    LOG_FILE,
    EncodedSourceEpisodes,
    NaivePolicy,
    checkpoint_iterations,
    checkpoint_path,
    mapped_target_returns,
    source_preference_pairs,
    train_action_encoder,
)
from cdpc.data import TargetDataset
from cdpc.data.arrays import flat_layout
from cdpc.data.source import SourceDataset
from conftest import section
from cdpc.models import MLPMap, StateDecoder, StateEncoder
from cdpc.threads import torch_threads

SOURCE_STATE, SOURCE_ACTION, TARGET_STATE, TARGET_ACTION = 2, 2, 3, 2


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    with torch_threads(1):
        yield


def make_source(observations: list, actions: list, rewards: list) -> SourceDataset:
    lengths = [len(a) for a in actions]
    return SourceDataset(env_id="synthetic-source", **flat_layout({
        "observations": [np.asarray(o, np.float32) for o in observations],
        "actions": [np.asarray(a, np.float32) for a in actions],
        "terminations": [np.zeros(n, bool) for n in lengths],
        "truncations": [np.r_[np.zeros(n - 1, bool), True] for n in lengths]}),
        rewards=np.concatenate([np.asarray(r, np.float64) for r in rewards]),
        behaviour=np.array(["random"] * len(lengths)))


def known_reward_model(weights: dict[int, float]) -> RewardModel:
    """r(s, a, s') = Σ_k w_k·feature_k exactly (one ReLU unit kept positive by a bias of 10)."""
    model = RewardModel(TARGET_STATE, TARGET_ACTION, hidden=(1,))
    with torch.no_grad():
        first, last = model.net[0], model.net[2]
        first.weight.zero_()
        for index, weight in weights.items():
            first.weight[0, index] = weight
        first.bias.fill_(10.0)
        last.weight.fill_(1.0)
        last.bias.fill_(-10.0)
    return model.eval()


def linear_map(weight, bias, **bounds) -> MLPMap:
    """An MLPMap without hidden layers: x ↦ W x + b (squashed into the bounds when given)."""
    weight = torch.as_tensor(weight, dtype=torch.float32)
    model = MLPMap(weight.shape[1], weight.shape[0], hidden=(), **bounds)
    with torch.no_grad():
        model.net[0].weight.copy_(weight)
        model.net[0].bias.copy_(torch.as_tensor(bias, dtype=torch.float32))
    return model.eval()


@pytest.fixture(scope="module")
def synthetic_source():
    """Source episodes of varied length whose return is the sum of the first action component.

    Each episode's actions lean one way (a per-episode bias), so returns spread widely.
    """
    rng = np.random.default_rng(0)
    observations, actions, rewards = [], [], []
    for _ in range(40):
        length = int(rng.integers(6, 13))
        lean = rng.uniform(-0.8, 0.8)
        step_actions = np.clip(rng.uniform(-1, 1, (length, SOURCE_ACTION)) * 0.5 + [lean, 0.0], -1, 1)
        observations.append(np.cumsum(rng.normal(0, 0.3, (length + 1, SOURCE_STATE)), axis=0))
        actions.append(step_actions)
        rewards.append(step_actions[:, 0])
    return make_source(observations, actions, rewards)


def small_settings(**overrides) -> config.NaiveParams:
    """params.yaml's naive_cdpc section, smaller."""
    base = dict(iterations=40, batch_pairs=16, lr=3e-3, checkpoint_every=10, source_pairs=300, hidden=[16, 16])
    return section("naive_cdpc", **{**base, **overrides})


def frozen_state_encoder() -> StateEncoder:
    torch.manual_seed(5)
    return StateEncoder(SOURCE_STATE, TARGET_STATE).eval()


# ------------------------------------------------------------------ labelled source pairs


def test_source_pairs_are_distinct_and_labelled_by_true_source_return():
    returns = np.array([1.0, 3.0, 3.0, -2.0, 0.5])
    source = make_source([np.zeros((2, SOURCE_STATE))] * 5, [np.zeros((1, SOURCE_ACTION))] * 5,
                         [[r] for r in returns])
    first, second, label = source_preference_pairs(source, 10, seed=0)  # all 10 unordered pairs
    assert (first != second).all()
    assert len({frozenset(p) for p in zip(first, second)}) == 10
    expected = np.where(returns[first] > returns[second], 1.0, np.where(returns[first] < returns[second], 0.0, 0.5))
    np.testing.assert_array_equal(label, expected)
    assert 0.5 in label  # episodes 1 and 2 tie
    assert 0 < (first < second).sum() < 10  # the order within a pair is random
    again = source_preference_pairs(source, 10, seed=0)
    for a, b in zip((first, second, label), again):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="n_pairs"):
        source_preference_pairs(source, 11, seed=0)


def test_source_pairs_from_many_episodes_are_drawn_without_repeats():
    episodes = 2000  # 2e6 possible pairs: the drawing branch, not the enumeration
    source = make_source([np.zeros((2, SOURCE_STATE))] * episodes, [np.zeros((1, SOURCE_ACTION))] * episodes,
                         [[float(i % 7)] for i in range(episodes)])
    first, second, label = source_preference_pairs(source, 300, seed=1)
    assert len({frozenset(p) for p in zip(first, second)}) == 300 and (first != second).all()
    gap = source.returns[first] - source.returns[second]
    np.testing.assert_array_equal(label, np.where(gap > 0, 1.0, np.where(gap < 0, 0.0, 0.5)))


# ------------------------------------------------------------------ the loss, by hand


def test_loss_matches_a_hand_computation_with_padding():
    # two source trajectories of 2 and 3 steps
    states = [np.array([[0.1, 0.2], [0.3, -0.1], [0.0, 0.4]]),
              np.array([[1.0, 0.0], [0.5, 0.5], [-0.2, 0.1], [0.3, 0.3]])]
    actions = [np.array([[0.5, -0.2], [0.1, 0.9]]), np.array([[-0.7, 0.3], [0.2, 0.2], [0.9, -0.4]])]
    source = make_source(states, actions, [[0.0, 0.0], [0.0, 0.0, 0.0]])
    W, b = np.array([[1.0, 0.5], [-0.3, 2.0], [0.7, -1.0]]), np.array([0.1, -0.2, 0.3])  # φ: 2 → 3
    V, c = np.array([[0.8, -0.5], [1.5, 0.4]]), np.array([0.05, -0.1])  # ψ's pre-squash affine map
    low, high = np.array([-1.0, -2.0]), np.array([1.0, 2.0])
    phi = linear_map(W, b)
    psi = linear_map(V, c, low=low, high=high)
    # r(s, a, s') = s[0] + 2·a[1] + 0.5·s'[2]   (feature layout: s 0..2, a 3..4, s' 5..7)
    reward_model = known_reward_model({0: 1.0, 4: 2.0, 7: 0.5})

    def hand_return(s, a):
        target_states = s @ W.T + b
        target_actions = low + (np.tanh(a @ V.T + c) + 1) / 2 * (high - low)
        return sum(target_states[t, 0] + 2 * target_actions[t, 1] + 0.5 * target_states[t + 1, 2]
                   for t in range(len(a)))

    expected = np.array([hand_return(s, a) for s, a in zip(states, actions)])
    episodes = EncodedSourceEpisodes(source, phi)
    batch = episodes.batch(torch.tensor([0, 1]))
    assert batch[3].tolist() == [[True, True, False], [True, True, True]]
    returns = mapped_target_returns(psi, reward_model, *batch)
    np.testing.assert_allclose(returns.detach().numpy(), expected, rtol=1e-5, atol=1e-5)

    # trajectory 1 preferred (y = 0 with trajectory 0 first): log(1 + exp(R0 − R1))
    loss = losses.preference_loss(returns[:1], returns[1:], torch.tensor([0.0]))
    assert loss.item() == pytest.approx(np.log1p(np.exp(expected[0] - expected[1])), rel=1e-5)
    loss.backward()
    assert psi.net[0].weight.grad is not None and psi.net[0].weight.grad.abs().sum() > 0


# ------------------------------------------------------------------ what ψ learns


def pair_accuracy(action_encoder, reward_model, episodes, first, second, label) -> float:
    with torch.no_grad():
        returns = mapped_target_returns(action_encoder, reward_model,
                                        *episodes.batch(torch.as_tensor(np.concatenate([first, second]))))
    returns_first, returns_second = returns.chunk(2)
    strict = torch.as_tensor(label != 0.5)
    return float(((returns_first > returns_second) == torch.as_tensor(label == 1))[strict].float().mean())


def test_psi_learns_to_send_good_source_actions_where_the_reward_model_pays(synthetic_source, tmp_path):
    # the target reward model pays for the second target action component only; the source
    # return is the sum of the first source component: ψ must carry a_src[0] up into a_tar[1]
    reward_model = known_reward_model({3 + 1: 1.0})
    encoder = frozen_state_encoder()
    reward_before = {k: v.clone() for k, v in reward_model.state_dict().items()}
    psi, log = train_action_encoder(synthetic_source, encoder, reward_model, -np.ones(2), np.ones(2),
                                    small_settings(iterations=150), seed=0, out_dir=tmp_path, progress=False)
    with torch.no_grad():
        toward = psi(torch.tensor([[1.0, 0.0], [-1.0, 0.0]]))
    assert toward[0, 1] - toward[1, 1] > 1.0

    episodes = EncodedSourceEpisodes(synthetic_source, encoder)
    pairs = source_preference_pairs(synthetic_source, 300, seed=0)
    untrained = MLPMap.load(checkpoint_path(tmp_path, 0))
    before = pair_accuracy(untrained, reward_model, episodes, *pairs)
    after = pair_accuracy(psi, reward_model, episodes, *pairs)
    assert after >= 0.9 and after > before
    assert log["loss"].iloc[-20:].mean() < log["loss"].iloc[:20].mean()
    # the reward model and φ are the caller's, untouched and still trainable
    for key, value in reward_model.state_dict().items():
        assert torch.equal(value, reward_before[key]), key
    assert all(p.requires_grad for p in reward_model.parameters())
    assert all(p.requires_grad for p in encoder.parameters())


# ------------------------------------------------------------------ checkpoints and resume


def test_checkpoints_log_and_the_final_encoder(synthetic_source, tmp_path):
    psi, log = train_action_encoder(synthetic_source, frozen_state_encoder(), known_reward_model({4: 1.0}),
                                    -np.ones(2), np.ones(2), small_settings(iterations=35), seed=1,
                                    out_dir=tmp_path, progress=False)
    assert checkpoint_iterations(tmp_path) == [0, 10, 20, 30, 35]
    final = torch.load(tmp_path / "action_encoder.pt", weights_only=True)["state_dict"]
    last = torch.load(checkpoint_path(tmp_path, 35), weights_only=True)["state_dict"]
    for key, value in final.items():
        assert torch.equal(value, last[key]) and torch.equal(value, psi.state_dict()[key]), key
    written = pd.read_csv(tmp_path / LOG_FILE)
    assert list(written.columns) == list(log.columns) and len(written) == len(log) == 35
    assert written["iteration"].tolist() == list(range(1, 36))


def test_a_killed_run_resumes_to_the_same_encoder(synthetic_source, tmp_path, monkeypatch):
    args = (synthetic_source, frozen_state_encoder(), known_reward_model({4: 1.0}), -np.ones(2), np.ones(2),
            small_settings())
    whole, whole_log = train_action_encoder(*args, seed=3, out_dir=tmp_path / "whole", progress=False)

    calls = {"n": 0}
    real_loss = losses.preference_loss

    def dies_at_step_25(*a, **k):
        calls["n"] += 1
        if calls["n"] == 25:
            raise KeyboardInterrupt("killed")
        return real_loss(*a, **k)

    monkeypatch.setattr(losses, "preference_loss", dies_at_step_25)
    with pytest.raises(KeyboardInterrupt):
        train_action_encoder(*args, seed=3, out_dir=tmp_path / "killed", progress=False)
    monkeypatch.setattr(losses, "preference_loss", real_loss)
    assert checkpoint_iterations(tmp_path / "killed") == [0, 10, 20]
    resumed, resumed_log = train_action_encoder(*args, seed=3, out_dir=tmp_path / "killed", progress=False)
    for key, value in whole.state_dict().items():
        assert torch.equal(value, resumed.state_dict()[key]), key
    pd.testing.assert_frame_equal(whole_log, resumed_log)
    for iteration in (10, 20, 30, 40):
        a, b = (torch.load(checkpoint_path(d, iteration), weights_only=True)["state_dict"]
                for d in (tmp_path / "whole", tmp_path / "killed"))
        assert all(torch.equal(a[k], b[k]) for k in a), iteration


def test_another_seed_does_not_resume_a_finished_run(synthetic_source, tmp_path):
    args = (synthetic_source, frozen_state_encoder(), known_reward_model({4: 1.0}), -np.ones(2), np.ones(2),
            small_settings(iterations=10))
    first, _ = train_action_encoder(*args, seed=0, out_dir=tmp_path, progress=False)
    second, _ = train_action_encoder(*args, seed=1, out_dir=tmp_path, progress=False)
    assert not torch.equal(first.net[0].weight, second.net[0].weight)


# ------------------------------------------------------------------ inputs refused


def test_only_a_source_dataset_and_the_learners_reward_model_are_taken(synthetic_source, tmp_path):
    target_view = TargetDataset(env_id="t", observations=synthetic_source.observations,
                                actions=synthetic_source.actions, terminations=synthetic_source.terminations,
                                truncations=synthetic_source.truncations,
                                episode_lengths=synthetic_source.episode_lengths)
    encoder, reward_model = frozen_state_encoder(), known_reward_model({4: 1.0})
    with pytest.raises(TypeError, match="SourceDataset"):
        train_action_encoder(target_view, encoder, reward_model, -np.ones(2), np.ones(2), small_settings(),
                             seed=0, out_dir=tmp_path, progress=False)
    with pytest.raises(TypeError, match="RewardModel"):
        train_action_encoder(synthetic_source, encoder, lambda x: x.sum(-1), -np.ones(2), np.ones(2),
                             small_settings(), seed=0, out_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="action box"):
        train_action_encoder(synthetic_source, encoder, reward_model, -np.ones(3), np.ones(3), small_settings(),
                             seed=0, out_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="state_encoder"):
        train_action_encoder(synthetic_source, StateEncoder(SOURCE_STATE, 4), reward_model, -np.ones(2),
                             np.ones(2), small_settings(), seed=0, out_dir=tmp_path, progress=False)


@pytest.mark.parametrize("bad", [dict(iterations=0), dict(batch_pairs=-1), dict(lr=0.0), dict(checkpoint_every=1.5),
                                 dict(source_pairs=True), dict(hidden=[]), dict(hidden=[64, 0]),
                                 dict(equal_threshold=-1.0)])
def test_bad_settings_are_refused(bad):
    field = next(iter(bad))
    with pytest.raises(config.ParamsError, match=f"naive_cdpc.{field} = "):
        config.validate_section("naive_cdpc", {**dataclasses.asdict(section("naive_cdpc")), **bad})


# ------------------------------------------------------------------ the policy in the target


@pytest.fixture(scope="module")
def source_expert(tmp_path_factory):
    from stable_baselines3 import SAC

    from cdpc.envs import make_env
    from cdpc.experts import load_expert, save_expert

    path = tmp_path_factory.mktemp("expert") / "expert.zip"
    env = make_env("cdpc/Reacher-obsreward-v0")
    save_expert(SAC("MlpPolicy", env, buffer_size=100, policy_kwargs={"net_arch": [8, 8]}, seed=0, device="cpu"), path)
    env.close()
    return load_expert(path, device="cpu")


def test_the_policy_decodes_the_history_and_resets_it(source_expert):
    from cdpc.experts import policy_actions

    torch.manual_seed(0)
    target_obs_dim, target_act_dim = 13, 3  # Reacher-3joints
    decoder = StateDecoder(target_obs_dim, 10, hidden=8).eval()
    psi = MLPMap(2, target_act_dim, hidden=(8,), low=-np.ones(3), high=np.ones(3)).eval()
    policy = NaivePolicy(source_expert, decoder, psi)
    observations = np.random.default_rng(0).normal(size=(6, target_obs_dim))

    def expected_action(history):
        with torch.no_grad():
            source_state = decoder(torch.as_tensor(history[None], dtype=torch.float32))[:, -1]
            return psi(policy_actions(source_expert, source_state, deterministic=True))[0].numpy()

    policy.reset(0)
    actions = [policy(obs) for obs in observations]
    for t, action in enumerate(actions):  # step t's action uses the observations up to t
        np.testing.assert_allclose(action, expected_action(observations[: t + 1]), atol=1e-5)
    assert actions[0].shape == (target_act_dim,) and (np.abs(actions[0]) <= 1).all()
    with_history = policy(observations[0])
    assert not np.allclose(with_history, actions[0], atol=1e-7)  # the history matters ...
    policy.reset(1)
    np.testing.assert_array_equal(policy(observations[0]), actions[0])  # ... and reset forgets it


def test_the_evaluation_resets_the_policy_for_its_episodes(source_expert, monkeypatch):
    from cdpc.experts import evaluate_returns

    torch.manual_seed(0)
    policy = NaivePolicy(source_expert, StateDecoder(13, 10, hidden=8),
                         MLPMap(2, 3, hidden=(8,), low=-np.ones(3), high=np.ones(3)))
    seeds = []
    real_reset = policy.reset
    monkeypatch.setattr(policy, "reset", lambda seed=None: (seeds.append(seed), real_reset(seed)))
    returns = evaluate_returns(policy, "cdpc/Reacher-3joints-v0", episodes=2, seed=10,
                               env_kwargs={"max_episode_steps": 4})
    assert seeds == [[10, 11]] and np.isfinite(returns).all()  # both episodes in lockstep, each with its seed
