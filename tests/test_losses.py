"""Each loss of Eq. 2–5 against a computation by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cdpc import losses
from cdpc.envs.simulate import simulate
from cdpc.envs import make_env


def test_preference_loss_is_equation_2_for_strict_labels():
    r1, r2 = torch.tensor([1.0, -2.0]), torch.tensor([0.5, 1.0])
    labels = torch.tensor([1.0, 1.0])
    expected = np.mean([math.log(1 + math.exp(0.5 - 1.0)), math.log(1 + math.exp(1.0 + 2.0))])
    assert losses.preference_loss(r1, r2, labels).item() == pytest.approx(expected)
    # The second preferred is the same as swapping the pair.
    assert losses.preference_loss(r2, r1, 1 - labels).item() == pytest.approx(expected)


def test_preference_loss_equal_label_is_minimal_at_equal_returns():
    label = torch.tensor([0.5])
    at_equal = losses.preference_loss(torch.tensor([1.0]), torch.tensor([1.0]), label).item()
    apart = losses.preference_loss(torch.tensor([2.0]), torch.tensor([1.0]), label).item()
    assert at_equal == pytest.approx(math.log(2)) and apart > at_equal


def test_preference_loss_gradient_raises_the_preferred_return():
    r1 = torch.tensor([0.0], requires_grad=True)
    losses.preference_loss(r1, torch.tensor([0.0]), torch.tensor([1.0])).backward()
    assert r1.grad.item() == pytest.approx(-0.5)  # d/dR1 log(1 + exp(R2 - R1)) = -σ(R2 - R1)


def test_dcc_loss_with_the_simulator_is_zero_on_true_transitions_and_a_constant_target():
    env = make_env("Reacher-obsreward-v0")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (4, 2))
    states = np.repeat(obs[None], 4, axis=0)
    next_states = simulate(env, states, actions)
    decoded = torch.tensor(states, requires_grad=True)
    decoded_next = torch.tensor(next_states, requires_grad=True)
    sim = lambda s, a: simulate(env, s, a)  # noqa: E731
    loss = losses.dcc_loss_simulator(decoded, decoded_next, torch.tensor(actions), sim)
    assert loss.item() == pytest.approx(0.0, abs=1e-12)
    shifted = decoded_next.detach() + 0.1
    shifted.requires_grad_()
    loss = losses.dcc_loss_simulator(decoded, shifted, torch.tensor(actions), sim)
    assert loss.item() == pytest.approx(10 * 0.01)  # 10 dims, each off by 0.1
    loss.backward()
    assert decoded.grad is None  # the simulated next state is a constant
    np.testing.assert_allclose(shifted.grad.numpy(), 2 * 0.1 / 4)
    env.close()


def test_dcc_loss_with_a_learned_model_by_hand():
    model = lambda s, a: 2 * s + a  # noqa: E731
    decoded = torch.tensor([[1.0, 0.0]], requires_grad=True)
    loss = losses.dcc_loss_model(decoded, torch.tensor([[2.0, 2.0]]), torch.tensor([[1.0, 1.0]]), model)
    assert loss.item() == pytest.approx((3 - 2) ** 2 + (1 - 2) ** 2)
    loss.backward()
    assert decoded.grad.tolist() == [[4.0, -4.0]]  # gradient flows through the model
    with pytest.raises(ValueError, match="source_dynamics returned shape"):
        losses.dcc_loss_model(decoded, torch.zeros(1, 3), torch.zeros(1, 2), model)


def test_reconstruction_loss_by_hand():
    rec = torch.tensor([[1.0, 2.0]])
    target = torch.tensor([[0.0, 0.0]])
    assert losses.reconstruction_loss(rec, target).item() == pytest.approx(5.0)
    assert losses.reconstruction_loss(rec, target, scale=torch.tensor([1.0, 2.0])).item() == pytest.approx(2.0)


def test_total_loss_and_the_ablation_without_preferences():
    pref, dcc, rec = torch.tensor(1.0), torch.tensor(2.0), torch.tensor(3.0)
    betas = {"beta_dcc": 0.1, "beta_rec": 0.3}
    assert losses.total_loss(pref, dcc, rec, **betas, use_preferences=True).item() == pytest.approx(1 + 0.1 * 2 + 0.3 * 3)
    assert losses.total_loss(pref, dcc, rec, **betas, use_preferences=False).item() == pytest.approx(0.1 * 2 + 0.3 * 3)


def test_dcc_simulator_drops_rows_the_simulator_could_not_step():
    decoded_next = torch.tensor([[1.0, 1.0], [5.0, 5.0], [2.0, 0.0]], requires_grad=True)
    simulated = torch.tensor([[0.0, 1.0], [float("nan"), 0.0], [2.0, 2.0]])
    loss = losses.dcc_loss_simulator(torch.zeros(3, 2), decoded_next, torch.zeros(3, 1), lambda s, a: simulated)
    assert loss.item() == pytest.approx((1.0 + 4.0) / 2)  # the NaN row is left out of the mean
    loss.backward()
    assert decoded_next.grad[1].abs().sum() == 0
    nothing = losses.dcc_loss_simulator(torch.zeros(1, 2), decoded_next[:1], torch.zeros(1, 1),
                                        lambda s, a: torch.full((1, 2), float("inf")))
    assert nothing.item() == 0.0
