"""Tests of cdpc.data: collection, Minari storage, the reward firewall, preferences, ranking.

Datasets are small (a few hundred transitions of Reacher-3joints, 50-step episodes) with a
fixed deterministic "expert" function, so the whole file runs in seconds.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import pickle
import shutil

import h5py
import numpy as np
import pytest

from cdpc.data import (
    DatasetCorruptError,
    DatasetMismatchError,
    PreferenceLabels,
    check_metadata,
    collect_episodes,
    fit_bradley_terry,
    load_learner_dataset,
    load_source_dataset,
    make_preferences,
    read_behaviour,
    read_true_rewards,
    top_fraction,
    true_returns,
    win_rate_scores,
    write_dataset,
)
from cdpc import config
from cdpc.data import ranking, store
from conftest import section

ENV = "cdpc/Reacher-3joints-v0"
METADATA = {"domain": "target", "params": {"transitions": 520, "expert_ratio": 0.4}, "seed": 3}


def preference_settings(**values) -> config.PreferenceParams:
    """params.yaml's preferences section without held-out pairs, `values` replaced."""
    return section("preferences", **{"n_heldout_pairs": 0, "heldout_fraction": 0.0, **values})


def expert(obs: np.ndarray) -> np.ndarray:
    """A fixed deterministic stand-in for the SAC expert."""
    return np.tanh(obs[:3] - obs[3:6]).astype(np.float32)


def collect(seed=3, transitions=520, ratio=0.4, policy=expert):
    return collect_episodes(ENV, policy, transitions=transitions, expert_ratio=ratio, seed=seed, progress=False)


@pytest.fixture(scope="module")
def episodes():
    return collect()


@pytest.fixture(scope="module")
def dataset_path(episodes, tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("data") / "target", episodes, env_id=ENV, metadata=METADATA)


def spearman(a, b):
    rank = lambda x: np.argsort(np.argsort(x))  # noqa: E731 (no ties in these tests)
    return np.corrcoef(rank(a), rank(b))[0, 1]


# ------------------------------------------------------------------ collection


def test_collection_is_deterministic_exact_and_truncates_the_last_episode(episodes):
    again = collect()
    assert len(again) == len(episodes)
    for a, b in zip(episodes, again):
        for name in ("observations", "actions", "rewards", "terminations", "truncations"):
            assert np.array_equal(getattr(a, name), getattr(b, name))
        assert (a.behaviour, a.seed) == (b.behaviour, b.seed)
    assert sum(e.length for e in episodes) == 520
    assert [e.length for e in episodes] == [50] * 10 + [20]
    assert episodes[-1].truncations[-1] and episodes[-1].truncations.sum() == 1
    other = collect(seed=4)
    assert not np.array_equal(other[0].observations, episodes[0].observations)


def test_every_episode_has_its_own_initial_state(episodes):
    starts = np.stack([e.observations[0] for e in episodes])
    assert len(np.unique(starts, axis=0)) == len(episodes)
    seeds = [e.seed for e in episodes]
    assert seeds == list(range(seeds[0], seeds[0] + len(seeds)))


def test_expert_ratio_zero_and_one():
    random_only = collect(transitions=150, ratio=0.0, policy=None)
    assert {e.behaviour for e in random_only} == {"random"}
    expert_only = collect(transitions=150, ratio=1.0)
    assert {e.behaviour for e in expert_only} == {"expert"}
    ep = expert_only[0]
    assert np.allclose(ep.actions, np.stack([expert(o) for o in ep.observations[:-1]]))
    with pytest.raises(ValueError, match="needs an expert policy"):
        collect(ratio=0.5, policy=None)
    with pytest.raises(ValueError, match="expert_ratio must be in"):
        collect(ratio=1.5)


# ------------------------------------------------------------------ storage


def test_minari_round_trip_with_minaris_own_loaders(episodes, dataset_path, monkeypatch):
    import minari

    direct = minari.MinariDataset(dataset_path / "data")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(dataset_path.parent))
    by_id = minari.load_dataset(dataset_path.name)
    for loaded in (direct, by_id):
        assert loaded.total_episodes == len(episodes) and loaded.total_steps == 520
        for ep, stored in zip(episodes, loaded.iterate_episodes()):
            assert np.array_equal(stored.observations, ep.observations)
            assert np.array_equal(stored.actions, ep.actions)
            assert np.array_equal(stored.rewards, ep.rewards)
            assert np.array_equal(stored.terminations, ep.terminations)
            assert np.array_equal(stored.truncations, ep.truncations)
    assert direct.storage.metadata["cdpc"]["seed"] == 3
    assert list(read_behaviour(dataset_path)) == [e.behaviour for e in episodes]
    assert not (dataset_path.parent / ".minari").exists()


def test_learner_view_matches_the_episodes(episodes, dataset_path):
    view = load_learner_dataset(dataset_path, expected_metadata=METADATA)
    assert view.n_episodes == len(episodes) and view.n_transitions == 520
    for ep, steps in zip(episodes, view.episodes()):
        assert np.array_equal(steps.observations, ep.observations)
        assert np.array_equal(steps.actions, ep.actions)
        assert np.array_equal(steps.truncations, ep.truncations)
    t = view.transitions
    k = 60  # step 10 of episode 1
    assert np.array_equal(t.states[k], episodes[1].observations[10])
    assert np.array_equal(t.next_states[k], episodes[1].observations[11])
    assert np.array_equal(t.actions[k], episodes[1].actions[10])
    assert view.metadata["versions"]["minari"] and view.metadata["env_id"] == ENV
    with pytest.raises(ValueError):
        view.actions[0, 0] = 1.0  # read-only


def test_metadata_mismatch_names_the_file_and_keys(dataset_path):
    check_metadata(dataset_path, {"seed": 3, "params": {"expert_ratio": 0.4}})
    with pytest.raises(DatasetMismatchError) as error:
        check_metadata(dataset_path, {"seed": 4, "params": {"expert_ratio": 0.2}, "env_id": ENV})
    message = str(error.value)
    assert "cdpc.json" in message and "seed" in message and "params.expert_ratio" in message
    assert "env_id" not in message
    with pytest.raises(DatasetMismatchError):
        load_learner_dataset(dataset_path, expected_metadata={"seed": 4})


def test_truncated_or_incomplete_dataset_gives_a_clear_error(dataset_path, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(dataset_path, broken)
    data_file = broken / "data" / "main_data.hdf5"
    with open(data_file, "r+b") as handle:
        handle.truncate(data_file.stat().st_size // 2)
    for reader in (load_learner_dataset, read_true_rewards):
        with pytest.raises(DatasetCorruptError, match="main_data.hdf5"):
            reader(broken)
    (broken / "cdpc.json").unlink()
    with pytest.raises(DatasetCorruptError, match="cdpc.json"):
        load_learner_dataset(broken)


def test_a_killed_write_leaves_the_previous_dataset(episodes, dataset_path, tmp_path, monkeypatch):
    target = tmp_path / "target"
    shutil.copytree(dataset_path, target)

    def killed(*args, **kwargs):
        raise KeyboardInterrupt("killed while writing")

    monkeypatch.setattr(store, "_replace_folder", killed)
    with pytest.raises(KeyboardInterrupt):
        write_dataset(target, episodes[:2], env_id=ENV, metadata={**METADATA, "seed": 99})
    assert load_learner_dataset(target, expected_metadata=METADATA).n_episodes == len(episodes)
    assert [p.name for p in tmp_path.iterdir()] == ["target"]  # staging folder removed
    with pytest.raises(KeyboardInterrupt):
        write_dataset(tmp_path / "fresh", episodes[:2], env_id=ENV, metadata=METADATA)
    with pytest.raises(DatasetCorruptError, match="no dataset"):
        load_learner_dataset(tmp_path / "fresh")


def test_write_refuses_reserved_keys_and_foreign_folders(episodes, tmp_path):
    with pytest.raises(ValueError, match="n_episodes"):
        write_dataset(tmp_path / "d", episodes[:1], env_id=ENV, metadata={"n_episodes": 1})
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        write_dataset(tmp_path / "foreign", episodes[:1], env_id=ENV, metadata={})


def test_source_dataset_keeps_rewards_and_refuses_target_data(episodes, dataset_path, tmp_path):
    source_path = write_dataset(tmp_path / "source", episodes, env_id=ENV, metadata={"domain": "source"})
    source = load_source_dataset(source_path)
    assert np.array_equal(source.rewards, np.concatenate([e.rewards for e in episodes]))
    assert np.allclose(source.returns, [e.total_reward for e in episodes])
    assert list(source.behaviour) == [e.behaviour for e in episodes]
    with pytest.raises(DatasetMismatchError, match="load_learner_dataset"):
        load_source_dataset(dataset_path)


# ------------------------------------------------------------------ the reward firewall


def _arrays_in(obj, seen=None):
    """Every numpy array reachable from obj's attributes, containers and cached properties."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        yield obj
    elif isinstance(obj, dict):
        for value in obj.values():
            yield from _arrays_in(value, seen)
    elif isinstance(obj, (list, tuple)):
        for value in obj:
            yield from _arrays_in(value, seen)
    elif hasattr(obj, "__dict__"):
        yield from _arrays_in(vars(obj), seen)


def test_the_learner_view_exposes_no_reward(episodes, tmp_path):
    rng = np.random.default_rng(0)
    marked = [dataclasses.replace(e, rewards=rng.uniform(1000.0, 2000.0, e.length)) for e in episodes]
    path = write_dataset(tmp_path / "marked", marked, env_id=ENV, metadata=METADATA)
    rewards = np.concatenate([e.rewards for e in marked])
    returns = np.array([e.rewards.sum() for e in marked])
    assert np.array_equal(true_returns(path), returns)  # the privileged accessor sees them

    view = load_learner_dataset(path)
    _ = view.transitions, view.episode_starts  # fill the cached views too
    names = set(dir(view)) | set(vars(view)) | set(view.metadata)
    assert not [n for n in names if any(w in n.lower() for w in ("reward", "return", "behaviour", "expert_mask"))]
    assert all(type(v).__module__.split(".")[0] in ("numpy", "builtins", "cdpc") for v in vars(view).values())
    for array in _arrays_in(view):
        if array.dtype.kind == "f":
            assert not np.isin(rewards, array).any() and not np.isin(returns, array).any()
            assert not np.isin(rewards.astype(np.float32), array.astype(np.float32)).any()
    blob = pickle.dumps(view)
    for value in np.concatenate([rewards[:50], returns]):
        assert np.float64(value).tobytes() not in blob
        assert np.float32(value).tobytes() not in blob
    assert not any(np.isin(returns, np.array([v for v in _numbers(view.metadata)], dtype=float)))


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def test_zeroing_the_stored_rewards_after_labelling_changes_nothing_a_learner_computes(episodes, tmp_path):
    path = write_dataset(tmp_path / "target", episodes, env_id=ENV, metadata=METADATA)
    settings = preference_settings(n_pairs=25, n_heldout_pairs=3, heldout_fraction=0.3, seed=1)
    make_preferences(true_returns(path), settings).save(tmp_path / "labels.npz")

    def what_a_reward_free_learner_computes():
        view = load_learner_dataset(path, expected_metadata=METADATA)
        labels = PreferenceLabels.load(tmp_path / "labels.npz", settings)
        scores = fit_bradley_terry(labels.train(), view.n_episodes)
        arrays = [view.observations, view.actions, view.terminations, view.truncations, view.episode_lengths,
                  view.transitions.states, view.transitions.next_states]
        return (arrays, scores, top_fraction(scores, 0.2), win_rate_scores(labels.train(), view.n_episodes),
                _trained_weights(view, labels, tmp_path / f"learners{len(list(tmp_path.glob('learners*')))}"))

    before = what_a_reward_free_learner_computes()
    zeroed = [dataclasses.replace(e, rewards=np.zeros_like(e.rewards)) for e in episodes]
    write_dataset(path, zeroed, env_id=ENV, metadata=METADATA)
    assert not true_returns(path).any()  # the rewards on disk really are zero now
    after = what_a_reward_free_learner_computes()

    for a, b in zip(before[0], after[0]):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    for a, b in zip(before[1:4], after[1:4]):
        assert a.tobytes() == b.tobytes()
    assert before[4] == after[4]  # the decoder, dynamics and BC weights, bit for bit

    # Editing the rewards in place, behind the writer's back, is caught as tampering.
    with h5py.File(path / "data" / "main_data.hdf5", "r+") as file:
        file["episode_0/rewards"][:] = 1.0
    with pytest.raises(DatasetCorruptError, match="altered"):
        load_learner_dataset(path)


def _trained_weights(view, labels, folder) -> list[bytes]:
    """A few steps of every learner on the learner's view: CDPC's decoder, dynamics and BC, the
    preference reward model (SAC-Off-RM, naive CDPC), DCC and CMD."""
    import torch

    from cdpc.baselines import train_reward_model
    from cdpc.baselines.cmd import train_cmd
    from cdpc.baselines.correspondence import fit_source_model
    from cdpc.baselines.dcc import train_dcc
    from cdpc.data import SourceDataset
    from cdpc.decoder_training import SourceSide, train_decoder
    from cdpc.envs.source_rewards import reacher_reward
    from cdpc.models import BCPolicy, EnsembleDynamics, Normalizer, StateDecoder, train_bc, train_dynamics

    side = SourceSide(reward=reacher_reward, policy=lambda s, g: torch.zeros(len(s), 2), step=lambda s, a: s,
                      state_dim=10, action_dim=2, state_normalizer=Normalizer(10))
    settings = section("decoder", iterations=3, batch_pairs=4, dcc_transitions=16, checkpoint_every=3, hidden=8)
    decoder = StateDecoder.load(train_decoder(view, labels.train(), side, settings, folder, seed=0, progress=False))
    torch.manual_seed(0)
    dynamics = EnsembleDynamics(view.observations.shape[1], view.actions.shape[1], members=2, hidden=8, layers=1)
    train_dynamics(dynamics, view.transitions, iterations=3, batch_size=8, seed=0, progress=False)
    bc = BCPolicy(view.observations.shape[1], view.actions.shape[1])
    train_bc(bc, view.transitions.states, view.transitions.actions, iterations=3, batch_size=8, seed=0, progress=False)
    reward_model, _ = train_reward_model(view, labels.train(), iterations=3, batch_pairs=4, seed=0, progress=False)
    # a stand-in source domain (the unsupervised baselines need one; its rewards are its own)
    source = SourceDataset(env_id="stand-in", observations=view.observations, actions=view.actions,
                           terminations=view.terminations, truncations=view.truncations,
                           episode_lengths=view.episode_lengths, metadata={"domain": "source"},
                           rewards=np.zeros(view.n_transitions), behaviour=np.array(["random"] * view.n_episodes))
    source_model = fit_source_model(source, hidden=8, layers=1, iterations=3, seed=0, progress=False)
    small = dict(batch_size=8, checkpoint_every=2, hidden=(8,), action_hidden=(8,), discriminator_hidden=(8,))
    dcc = train_dcc(view, source, source_model, section("dcc", rounds=1, steps_per_round=1, **small), seed=0,
                    out_dir=folder / "dcc", progress=False)
    cmd = train_cmd(view, source, source_model, section("cmd", steps=2, **small), seed=0, out_dir=folder / "cmd",
                    progress=False)
    learners = (decoder, dynamics, bc, reward_model, dcc.state_map, dcc.source_action_map, cmd.state_map)
    return [p.detach().numpy().tobytes() for model in learners for p in model.parameters()]


# Code that may read true target rewards (DESIGN.md §4: the teacher, the *-TR baselines,
# evaluation), and each way to read them. Extend these deliberately. This scan reads names;
# tests/test_firewall_stages.py checks the reward-free stages by what they compute.
TRUE_REWARD_ACCESSORS = ("read_true_rewards", "true_returns", "read_behaviour", "true_reward_transitions")
MAY_READ_TRUE_REWARDS = ("cdpc/data/__init__.py", "cdpc/data/firewall.py", "cdpc/data/preferences.py",
                         "cdpc/evaluate.py", "cdpc/baselines/sac_off_tr.py",
                         "notebooks/target_data.py",  # the teacher's stage
                         "notebooks/sac_off_tr.py")  # SAC-Off-TR's stage, trained on the true reward by design
# The raw reader of any stored field (rewards and behaviour included), and the file libraries.
MAY_READ_RAW_FIELDS = ("cdpc/data/",)
MAY_OPEN_DATASET_FILES = ("cdpc/data/store.py",)


def firewall_offenders(sources: dict[str, str]) -> list[str]:
    """What breaks the firewall in `sources` (project-relative path -> text)."""
    offenders = []
    for path, text in sorted(sources.items()):
        named = [name for name in TRUE_REWARD_ACCESSORS if name in text]
        if named and not path.startswith(MAY_READ_TRUE_REWARDS):
            offenders.append(f"{path} reads true rewards ({', '.join(named)})")
        if "read_episode_fields" in text and not path.startswith(MAY_READ_RAW_FIELDS):
            offenders.append(f"{path} reads stored fields directly (read_episode_fields)")
        if any(f"import {lib}" in text or f"from {lib}" in text for lib in ("minari", "h5py")) \
                and not path.startswith(MAY_OPEN_DATASET_FILES):
            offenders.append(f"{path} opens dataset files directly")
    return offenders


def test_only_privileged_code_names_the_true_reward_accessors():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    files = [*(root / "cdpc").rglob("*.py"), *(root / "notebooks").glob("*.py"), *(root / "scripts").glob("*.py"),
             *(root / "benchmarks").glob("*.py")]
    sources = {file.relative_to(root).as_posix(): file.read_text() for file in files}
    assert "notebooks/target_models.py" in sources and "notebooks/sweep_planner.py" in sources
    offenders = firewall_offenders(sources)
    assert not offenders, "reward firewall: " + "; ".join(offenders)


@pytest.mark.parametrize("path, leak", [
    ("notebooks/target_models.py", "ranking = true_reward_transitions(files.target_dataset)"),
    ("notebooks/decoder.py", "returns = data.true_returns(files.target_dataset)"),
    ("notebooks/baselines.py", "from cdpc.baselines.sac_off_tr import true_reward_transitions"),
    ("cdpc/decoder_training.py", "from cdpc.data.store import read_episode_fields"),
    ("notebooks/sweep_planner.py", "import h5py"),
    ("cdpc/baselines/naive_cdpc.py", "from minari import load_dataset"),
])
def test_the_firewall_scan_catches_a_planted_leak(path, leak):
    assert firewall_offenders({path: f"import numpy as np\n{leak}\n"})
    assert not firewall_offenders({path: "import numpy as np\n"})


# ------------------------------------------------------------------ the teacher


@pytest.fixture(scope="module")
def synthetic_returns():
    return np.random.default_rng(7).normal(size=1000)


def test_deterministic_labels_agree_with_the_returns(synthetic_returns):
    R = synthetic_returns
    labels = make_preferences(R, preference_settings(n_pairs=2000, seed=2))
    assert set(np.unique(labels.label)) <= {0.0, 1.0}
    assert np.array_equal(labels.label == 1.0, R[labels.first] > R[labels.second])
    assert 0.4 < labels.label.mean() < 0.6  # pairs are shown in random order
    pairs = set(map(frozenset, zip(labels.first.tolist(), labels.second.tolist())))
    assert len(pairs) == 2000  # distinct pairs


def test_bradley_terry_labels_follow_the_sigmoid(synthetic_returns):
    R = synthetic_returns
    settings = preference_settings(n_pairs=20000, teacher="bradley_terry", temperature=0.5, seed=3)
    labels = make_preferences(R, settings)
    p_first = 1 / (1 + np.exp(-(R[labels.first] - R[labels.second]) / 0.5))
    for low, high in ((0.0, 0.3), (0.3, 0.7), (0.7, 1.0)):
        band = (p_first >= low) & (p_first < high)
        assert abs(labels.label[band].mean() - p_first[band].mean()) < 0.02
    cold = make_preferences(R, dataclasses.replace(settings, temperature=1e-6))
    assert np.mean(cold.label == (R[cold.first] > R[cold.second])) > 0.999


@pytest.mark.parametrize("ratio", [0.1, 0.2, 0.5])
def test_flip_ratio_measured_on_a_large_sample(synthetic_returns, ratio):
    R = synthetic_returns
    settings = preference_settings(n_pairs=20000, seed=4, flip_ratio=ratio)
    labels = make_preferences(R, settings)
    truth = (R[labels.first] > R[labels.second]).astype(float)
    assert abs(np.mean(labels.label != truth) - ratio) < 0.02
    clean = make_preferences(R, dataclasses.replace(settings, flip_ratio=0.0))
    assert np.array_equal(clean.first, labels.first) and np.array_equal(clean.second, labels.second)


def test_equal_threshold_gives_equal_labels():
    R = np.arange(40, dtype=float)
    labels = make_preferences(R, preference_settings(n_pairs=500, equal_threshold=2.0, flip_ratio=0.5, seed=5))
    diff = np.abs(R[labels.first] - R[labels.second])
    assert np.array_equal(labels.label == 0.5, diff <= 2.0)
    assert 0 < (labels.label == 0.5).sum() < 500


def test_heldout_pairs_never_share_a_trajectory_with_training_pairs(synthetic_returns):
    R = synthetic_returns
    settings = preference_settings(n_pairs=3000, n_heldout_pairs=400, heldout_fraction=0.25, flip_ratio=0.5, seed=6)
    labels = make_preferences(R, settings)
    train, held = labels.train(), labels.heldout_pairs()
    assert (len(train), len(held)) == (3000, 400)
    train_ids = set(train.first) | set(train.second)
    held_ids = set(held.first) | set(held.second)
    assert not train_ids & held_ids and len(held_ids) <= 250
    # held-out labels are the teacher's, unflipped
    assert np.array_equal(held.label == 1.0, R[held.first] > R[held.second])


def test_labels_are_reproducible_and_round_trip(synthetic_returns, tmp_path):
    settings = preference_settings(n_pairs=300, n_heldout_pairs=20, heldout_fraction=0.1,
                                   teacher="bradley_terry", flip_ratio=0.1, seed=8)
    a, b = make_preferences(synthetic_returns, settings), make_preferences(synthetic_returns, settings)
    assert all(np.array_equal(getattr(a, n), getattr(b, n)) for n in ("first", "second", "label", "heldout"))
    c = make_preferences(synthetic_returns, dataclasses.replace(settings, seed=9))
    assert not np.array_equal(a.first, c.first)

    a.save(tmp_path / "labels.npz")
    loaded = PreferenceLabels.load(tmp_path / "labels.npz", settings)
    assert loaded.content_hash() == a.content_hash() and loaded.settings == settings
    assert json.loads((tmp_path / "labels.npz.json").read_text())["n_pairs"] == 320
    with pytest.raises(ValueError, match="other settings; differing: seed"):
        PreferenceLabels.load(tmp_path / "labels.npz", dataclasses.replace(settings, seed=1))
    raw = (tmp_path / "labels.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="cut.npz"):
        PreferenceLabels.load(tmp_path / "cut.npz")


@pytest.mark.parametrize("kwargs, message", [
    ({"flip_ratio": 1.5}, r"preferences.flip_ratio = 1.5 is not allowed: expected a probability in \[0, 1\]"),
    ({"teacher": "oracle"}, "preferences.teacher = 'oracle' is not allowed: expected one of deterministic, "
                            "bradley_terry"),
    ({"temperature": 0.0}, "preferences.temperature = 0.0 is not allowed: expected a finite number > 0"),
    ({"equal_threshold": -1.0}, "preferences.equal_threshold = -1.0 is not allowed: expected a finite number >= 0"),
    ({"n_pairs": 0}, "preferences.n_pairs = 0 is not allowed: expected an integer >= 1"),
    ({"heldout_fraction": 1.0}, r"preferences.heldout_fraction = 1.0 is not allowed: expected a share in \(0, 1\)"),
    ({"heldout_fraction": 0.0}, r"preferences.heldout_fraction = 0.0 is not allowed: expected a share in \(0, 1\)"),
    ({"n_heldout_pairs": 0}, "preferences.n_heldout_pairs = 0 is not allowed: expected an integer >= 1"),
])
def test_bad_settings_are_refused_with_the_parameter_named(kwargs, message):
    with pytest.raises(config.ParamsError, match=message):
        config.validate_section("preferences", {**dataclasses.asdict(section("preferences")), **kwargs})


def test_labels_without_heldout_pairs_round_trip(synthetic_returns, tmp_path):
    """Settings params.yaml does not allow (no held-out pairs) still load back: a header is a record, not params."""
    settings = preference_settings(n_pairs=10)
    make_preferences(synthetic_returns, settings).save(tmp_path / "labels.npz")
    assert PreferenceLabels.load(tmp_path / "labels.npz", settings).settings == settings


def test_impossible_requests_are_refused():
    with pytest.raises(ValueError, match="n_pairs=46 is more than the 45 distinct pairs of 10 trajectories"):
        make_preferences(np.arange(10.0), preference_settings(n_pairs=46))
    with pytest.raises(ValueError, match="n_heldout_pairs"):
        make_preferences(np.arange(10.0), preference_settings(n_pairs=5, n_heldout_pairs=5, heldout_fraction=0.3))
    with pytest.raises(ValueError, match="returns must be"):
        make_preferences(np.array([1.0, np.nan]), preference_settings(n_pairs=1))


# ------------------------------------------------------------------ ranking


def test_bradley_terry_ranking_recovers_the_returns_from_labels_alone():
    R = np.random.default_rng(11).normal(size=200)
    labels = make_preferences(R, preference_settings(n_pairs=3000, seed=12))
    scores = fit_bradley_terry(labels, 200)
    assert spearman(scores, R) > 0.9
    assert np.array_equal(scores, fit_bradley_terry(labels, 200))  # deterministic
    assert spearman(win_rate_scores(labels, 200), R) > 0.9
    best = top_fraction(scores, 0.1)
    assert len(best) == 20 and np.mean(R[best] > np.quantile(R, 0.8)) > 0.8
    for function in (ranking.fit_bradley_terry, ranking.win_rate_scores, ranking.top_fraction):
        params = inspect.signature(function).parameters
        assert not [p for p in params if "return" in p or "reward" in p]


def test_top_fraction_order_ties_and_bad_fraction():
    assert list(top_fraction(np.array([0.1, 0.5, 0.5, -1.0]), 0.5)) == [1, 2]
    assert list(top_fraction(np.array([3.0, 1.0, 2.0]), 0.01)) == [0]
    with pytest.raises(ValueError, match="fraction must be in"):
        top_fraction(np.zeros(3), 0.0)
