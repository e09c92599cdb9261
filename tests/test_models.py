"""Tests of cdpc.models: shapes, normalisation, checkpoints, the batched ensemble, training.

Kept small (tiny networks, a few hundred iterations, 500 Reacher-3joints transitions) so
the file runs in well under half a minute on two CPU cores.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cdpc.data import TargetDataset, collect_episodes
from cdpc.io import CorruptFileError, write_bytes_verified
from cdpc.models import (
    BCPolicy,
    EnsembleDynamics,
    Normalizer,
    StateDecoder,
    StateEncoder,
    dynamics_normalizers,
    train_bc,
    train_dynamics,
)
from cdpc.threads import torch_threads

ENV = "cdpc/Reacher-3joints-v0"


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny networks on a shared 2-core machine: intra-op threads only contend (measured here:
    100 BC steps took 16 s with 2 threads against 0.2 s with 1)."""
    with torch_threads(1):
        yield


@pytest.fixture(scope="module")
def reacher_data() -> TargetDataset:
    """500 uniform-random transitions as the learner sees them: no rewards."""
    episodes = collect_episodes(ENV, None, transitions=500, expert_ratio=0.0, seed=0, progress=False)
    return TargetDataset(
        env_id=ENV,
        observations=np.concatenate([e.observations for e in episodes]),
        actions=np.concatenate([e.actions for e in episodes]),
        terminations=np.concatenate([e.terminations for e in episodes]),
        truncations=np.concatenate([e.truncations for e in episodes]),
        episode_lengths=np.array([len(e.actions) for e in episodes]),
    )


# --- Normalizer ---------------------------------------------------------------------------

def test_normalizer_round_trip_and_std_floor():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(1000, 4))
    data[:, 3] = 7.0  # a constant dimension: std 0 must not divide by zero
    norm = Normalizer.from_data(data)
    x = torch.as_tensor(data, dtype=torch.float32)
    z = norm.normalize(x)
    assert torch.isfinite(z).all()
    assert torch.allclose(z[:, :3].mean(0), torch.zeros(3), atol=1e-4)
    assert torch.allclose(z[:, :3].std(0, unbiased=False), torch.ones(3), atol=1e-3)
    assert torch.allclose(norm.denormalize(z), x, atol=1e-5)
    assert float(norm.std[3]) == pytest.approx(norm.min_std)
    assert set(dict(norm.named_buffers())) == {"mean", "std"}  # saved with any model holding it
    with pytest.raises(ValueError, match="x must have shape"):
        norm.normalize(torch.zeros(2, 5))


# --- Decoder and encoder ------------------------------------------------------------------

def test_decoder_encoder_shapes_and_units():
    torch.manual_seed(0)
    source_norm = Normalizer(2, mean=[10.0, -5.0], std=[0.1, 0.1])
    decoder = StateDecoder(5, 2, hidden=16, source_normalizer=source_norm).eval()
    decoded = decoder(torch.randn(3, 7, 5))
    assert decoded.shape == (3, 7, 2)
    assert (decoded[..., 0] - 10.0).abs().max() < 5.0  # output is in source units
    encoder = StateEncoder(2, 5, source_normalizer=source_norm)
    assert encoder(decoded).shape == (3, 7, 5)
    assert encoder(torch.zeros(4, 2)).shape == (4, 5)


def test_decoder_dropout_is_applied_in_training_mode():
    torch.manual_seed(0)
    decoder = StateDecoder(3, 2, hidden=32, dropout=0.5)
    x = torch.randn(2, 4, 3)
    decoder.train()
    assert not torch.equal(decoder(x), decoder(x))
    decoder.eval()
    assert torch.equal(decoder(x), decoder(x))


def test_decoder_step_t_depends_only_on_the_past():
    """An LSTM reads left to right: changing step 5 leaves steps 0–4 unchanged."""
    torch.manual_seed(0)
    decoder = StateDecoder(3, 2, hidden=16).eval()
    x = torch.randn(1, 8, 3)
    y = x.clone()
    y[0, 5] += 1.0
    assert torch.equal(decoder(x)[0, :5], decoder(y)[0, :5])
    assert not torch.equal(decoder(x)[0, 5:], decoder(y)[0, 5:])


@pytest.mark.parametrize("bad, match", [(torch.zeros(7, 5), "target_states must have shape"),
                                        (torch.zeros(2, 7, 4), "target_states must have shape")])
def test_decoder_rejects_wrong_shapes(bad, match):
    with pytest.raises(ValueError, match=match):
        StateDecoder(5, 2, hidden=8)(bad)


def test_encoder_rejects_wrong_shapes():
    with pytest.raises(ValueError, match="source_states must have shape"):
        StateEncoder(2, 5)(torch.zeros(3, 3))


def test_save_load_round_trip_identical_outputs(tmp_path):
    torch.manual_seed(0)
    norm_t = Normalizer(5, mean=np.arange(5.0), std=np.full(5, 2.0))
    norm_s = Normalizer(2, mean=[1.0, -1.0], std=[3.0, 0.5])
    models = {
        "decoder": (StateDecoder(5, 2, hidden=16, target_normalizer=norm_t, source_normalizer=norm_s),
                    torch.randn(2, 6, 5)),
        "encoder": (StateEncoder(2, 5, source_normalizer=norm_s, target_normalizer=norm_t), torch.randn(4, 2)),
        "dynamics": (EnsembleDynamics(5, 3, members=3, hidden=16, layers=2, state_normalizer=norm_t),
                     (torch.randn(4, 5), torch.randn(4, 3))),
        "bc": (BCPolicy(5, 3, low=[-2.0, -1.0, 0.0], high=[2.0, 1.0, 3.0], state_normalizer=norm_t),
               torch.randn(4, 5)),
    }
    for name, (model, inputs) in models.items():
        model.eval()
        path = tmp_path / f"{name}.pt"
        model.save(path)
        loaded = type(model).load(path).eval()
        args = inputs if isinstance(inputs, tuple) else (inputs,)
        assert torch.equal(model(*args), loaded(*args)), name
        for key, value in model.state_dict().items():  # normalizer stats and bounds included
            assert torch.equal(value, loaded.state_dict()[key]), (name, key)
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_the_same_weights_save_to_the_same_bytes(tmp_path):
    """Byte-stable checkpoints: a deterministic rerun of a stage keeps its outputs' DVC hashes."""
    from cdpc.resume import write_state

    torch.manual_seed(0)
    model = EnsembleDynamics(5, 3, members=2, hidden=8, layers=2)
    model.save(tmp_path / "a.pt")
    model.save(tmp_path / "b.pt")
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()
    states = []
    for run in ("first", "second"):
        optimizer = torch.optim.Adam(model.parameters())
        write_state(tmp_path / run, {"seed": 0}, modules={"dynamics": model}, optimizers={"optimizer": optimizer},
                    generator=torch.Generator().manual_seed(0), log=[], step=0)
        states.append((tmp_path / run / "training_state.pt").read_bytes())
    assert states[0] == states[1]


def test_load_rejects_wrong_class_and_corrupt_file(tmp_path):
    StateEncoder(2, 3).save(tmp_path / "encoder.pt")
    with pytest.raises(ValueError, match="holds a StateEncoder, expected a StateDecoder"):
        StateDecoder.load(tmp_path / "encoder.pt")
    write_bytes_verified(tmp_path / "junk.pt", b"not a checkpoint")  # its hash recorded: torch.load runs
    with pytest.raises(ValueError, match="junk.pt is not a readable StateDecoder checkpoint"):
        StateDecoder.load(tmp_path / "junk.pt")
    (tmp_path / "unhashed.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CorruptFileError, match="unhashed.pt: no SHA-256 was recorded"):
        StateDecoder.load(tmp_path / "unhashed.pt")
    with pytest.raises(FileNotFoundError):
        StateDecoder.load(tmp_path / "missing.pt")


# --- Ensemble dynamics --------------------------------------------------------------------

def test_ensemble_forward_equals_per_member_loop():
    """The batched matmul computes exactly what each member's own MLP would."""
    torch.manual_seed(0)
    norms = {"state_normalizer": Normalizer(4, mean=[1, 2, 3, 4], std=[1, 2, 3, 4]),
             "action_normalizer": Normalizer(2, mean=[0.5, 0.0], std=[2.0, 1.0]),
             "delta_normalizer": Normalizer(4, mean=[0.1] * 4, std=[0.2] * 4)}
    model = EnsembleDynamics(4, 2, members=3, hidden=8, layers=3, **norms)
    states, actions = torch.randn(3, 6, 4), torch.randn(3, 6, 2)
    batched = model(states, actions)
    layers = [module for module in model.net if hasattr(module, "weight")]
    for m in range(3):
        x = torch.cat([(states[m] - norms["state_normalizer"].mean) / norms["state_normalizer"].std,
                       (actions[m] - norms["action_normalizer"].mean) / norms["action_normalizer"].std], dim=-1)
        for i, layer in enumerate(layers):
            x = x @ layer.weight[m] + layer.bias[m, 0]
            if i < len(layers) - 1:
                x = torch.relu(x)
        expected = states[m] + x * 0.2 + 0.1
        assert (batched[m] - expected).abs().max() < 1e-5
    # a [B, d] batch is shared by every member
    shared = model(states[0], actions[0])
    assert shared.shape == (3, 6, 4)
    assert (shared[1] - model(states[0].expand(3, 6, 4), actions[0].expand(3, 6, 2))[1]).abs().max() < 1e-6


def test_ensemble_predict_modes_and_shapes():
    torch.manual_seed(0)
    model = EnsembleDynamics(4, 2, members=3, hidden=8, layers=2).eval()
    states, actions = torch.randn(5, 7, 4), torch.randn(5, 7, 2)
    every = model(states.reshape(-1, 4), actions.reshape(-1, 2))  # [3, 35, 4]
    mean = model.predict(states, actions, member="mean")
    assert mean.shape == (5, 7, 4)
    assert torch.allclose(mean.reshape(-1, 4), every.mean(0), atol=1e-6)
    assert torch.allclose(model.predict(states, actions, member=2).reshape(-1, 4), every[2], atol=1e-6)
    random = model.predict(states, actions, member="random", generator=torch.Generator().manual_seed(1))
    flat = random.reshape(-1, 1, 4)
    matches = (flat - every.transpose(0, 1)).abs().amax(-1) < 1e-6  # [35, 3]: which member each took
    assert matches.any(1).all()
    assert matches.float().argmax(1).unique().numel() > 1  # members really vary across samples
    spread = model.predict(states, actions, member="spread").reshape(-1, 4)
    expected = every[torch.arange(35) % 3, torch.arange(35)]  # sample i through member i mod 3
    assert (spread - expected).abs().max() < 1e-5
    assert not model.predict(states, actions).requires_grad


@pytest.mark.parametrize("call, match", [
    (lambda m: m(torch.zeros(6, 5), torch.zeros(6, 2)), "states must have shape"),
    (lambda m: m(torch.zeros(6, 4), torch.zeros(6, 3)), "actions must have shape"),
    (lambda m: m(torch.zeros(6, 4), torch.zeros(5, 2)), "must share their leading dimensions"),
    (lambda m: m(torch.zeros(2, 6, 4), torch.zeros(2, 6, 2)), "M = members = 3"),
    (lambda m: m.predict(torch.zeros(6, 4), torch.zeros(6, 2), member=3), "member must be in"),
    (lambda m: m.predict(torch.zeros(6, 4), torch.zeros(6, 2), member="median"), "member must be"),
])
def test_ensemble_rejects_wrong_inputs(call, match):
    model = EnsembleDynamics(4, 2, members=3, hidden=8, layers=2)
    with pytest.raises(ValueError, match=match):
        call(model)


def _train_small_dynamics(data, seed=0, iterations=300):
    torch.manual_seed(seed)
    model = EnsembleDynamics(data.observations.shape[1], data.actions.shape[1], members=3, hidden=64, layers=2,
                             **dynamics_normalizers(data.transitions))
    losses = train_dynamics(model, data.transitions, iterations=iterations, batch_size=64, seed=seed,
                            progress=False)
    return model, losses


def test_dynamics_training_beats_the_constant_model(reacher_data):
    model, losses = _train_small_dynamics(reacher_data)
    assert losses.shape == (300,)
    assert losses[-50:].mean() < 0.5 * losses[:10].mean()
    t = reacher_data.transitions
    predicted = model.predict(t.states, t.actions).numpy()
    model_error = ((predicted - t.next_states) ** 2).mean()
    constant_error = ((t.states - t.next_states) ** 2).mean()  # "next = current"
    assert model_error < 0.5 * constant_error


def test_dynamics_training_is_deterministic(reacher_data):
    first, losses_a = _train_small_dynamics(reacher_data, iterations=30)
    second, losses_b = _train_small_dynamics(reacher_data, iterations=30)
    np.testing.assert_array_equal(losses_a, losses_b)
    for key, value in first.state_dict().items():
        assert torch.equal(value, second.state_dict()[key]), key


def test_train_dynamics_rejects_bad_transitions(reacher_data):
    model = EnsembleDynamics(4, 2, members=2, hidden=8, layers=1)
    with pytest.raises(ValueError, match=r"transitions.states must have shape \[N, 4\]"):
        train_dynamics(model, reacher_data.transitions, iterations=1, seed=0, progress=False)
    with pytest.raises(ValueError, match="transitions must have states"):
        train_dynamics(model, np.zeros((3, 4)), iterations=1, seed=0, progress=False)


# --- Behaviour cloning --------------------------------------------------------------------

def _linear_teacher(n, seed=0):
    rng = np.random.default_rng(seed)
    weight = rng.normal(size=(3, 2))
    states = rng.normal(size=(n, 3)).astype(np.float32)
    actions = np.clip(states @ weight, -1.0, 1.0).astype(np.float32)
    return states, actions, weight


def test_bc_fits_a_deterministic_policy_within_bounds():
    states, actions, weight = _linear_teacher(2000)
    torch.manual_seed(0)
    policy = BCPolicy(3, 2, low=-1.0, high=1.0, state_normalizer=Normalizer.from_data(states))
    losses = train_bc(policy, states, actions, iterations=600, batch_size=128, seed=0, progress=False)
    assert losses[-50:].mean() < 0.1 * losses[:10].mean()
    test_states, test_actions, _ = _linear_teacher(500, seed=1)
    test_actions = np.clip(test_states @ weight, -1.0, 1.0)
    predicted = policy.act(test_states)
    assert isinstance(predicted, np.ndarray) and predicted.shape == (500, 2)
    assert np.abs(predicted - test_actions).mean() < 0.06
    assert ((predicted >= -1.0) & (predicted <= 1.0)).all()


def test_bc_output_is_scaled_to_asymmetric_bounds():
    torch.manual_seed(0)
    policy = BCPolicy(3, 2, low=[0.0, -5.0], high=[2.0, -4.0])
    with torch.no_grad():
        policy.net[-2].bias.fill_(100.0)  # saturate tanh at +1
    assert torch.allclose(policy(torch.zeros(1, 3)), torch.tensor([[2.0, -4.0]]))
    with torch.no_grad():
        policy.net[-2].bias.fill_(-100.0)
    assert torch.allclose(policy(torch.zeros(1, 3)), torch.tensor([[0.0, -5.0]]))


def test_bc_weights_select_the_samples_used():
    """Weight 0 on every pair of a conflicting teacher: the policy learns only the other."""
    states, actions, _ = _linear_teacher(600)
    conflicting = np.concatenate([actions, -actions])
    weights = np.concatenate([np.ones(600), np.zeros(600)])
    torch.manual_seed(0)
    policy = BCPolicy(3, 2)
    train_bc(policy, np.concatenate([states, states]), conflicting, iterations=300, seed=0, progress=False,
             weights=weights)
    assert np.abs(policy.act(states) - actions).mean() < 0.15


def test_bc_training_is_deterministic():
    states, actions, _ = _linear_teacher(300)
    results = []
    for _ in range(2):
        torch.manual_seed(3)
        policy = BCPolicy(3, 2)
        losses = train_bc(policy, states, actions, iterations=20, seed=3, progress=False)
        results.append((losses, policy.act(states)))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


def test_bc_rejects_wrong_inputs():
    policy = BCPolicy(3, 2)
    with pytest.raises(ValueError, match="states must have shape"):
        policy(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="actions must have shape"):
        train_bc(policy, np.zeros((4, 3)), np.zeros((4, 3)), iterations=1, seed=0, progress=False)
    with pytest.raises(ValueError, match="same number"):
        train_bc(policy, np.zeros((4, 3)), np.zeros((5, 2)), iterations=1, seed=0, progress=False)
    with pytest.raises(ValueError, match="weights must be"):
        train_bc(policy, np.zeros((4, 3)), np.zeros((4, 2)), iterations=1, seed=0, progress=False,
                 weights=np.zeros(4))
    with pytest.raises(ValueError, match="low and high"):
        BCPolicy(3, 2, low=1.0, high=-1.0)
