"""Imagination equals the slow composition of the models' modules, only faster.

The reference (kept here, not in the library): actions clamp(bc(s_t) + noise_t) rolled by
dynamics.predict(member="spread"), decoded by the decoder module, scored by the source reward
with zero source actions and summed by hand. Random models with non-trivial normalisers, so
that the folding of every normaliser into the inference forms is exercised.
"""

from __future__ import annotations

import pytest
import torch

from cdpc import mpc
from cdpc.envs.source_rewards import halfcheetah_reward, reacher_reward
from cdpc.imagination import Imagination
from cdpc.models import BCPolicy, EnsembleDynamics, MLPMap, Normalizer, StateDecoder

# (d_tar, a, d_src, a_src, reward, dynamics hidden, dynamics layers): Reacher-3joints sizes,
# and a HalfCheetah-sized source with a smaller, shallower dynamics model.
SIZES = {
    "reacher3": (13, 3, 10, 2, reacher_reward, 250, 5),
    "cheetah": (11, 4, 17, 6, halfcheetah_reward, 64, 2),
}
H, MEMBERS, LOW, HIGH, GAMMA = 7, 5, -0.5, 0.6, 0.95


def normalizer(dim: int, generator: torch.Generator, scale: float = 1.0) -> Normalizer:
    return Normalizer(dim, scale * torch.randn(dim, generator=generator),
                      scale * (torch.rand(dim, generator=generator) + 0.5))


def make_models(name: str, device: str = "cpu"):
    d, a, d_src, a_src, reward, hidden, layers = SIZES[name]
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(1)
    bc = BCPolicy(d, a, low=-0.8, high=0.9, state_normalizer=normalizer(d, g))
    dynamics = EnsembleDynamics(d, a, members=MEMBERS, hidden=hidden, layers=layers,
                                state_normalizer=normalizer(d, g), action_normalizer=normalizer(a, g),
                                delta_normalizer=normalizer(d, g, scale=0.05))
    decoder = StateDecoder(d, d_src, target_normalizer=normalizer(d, g), source_normalizer=normalizer(d_src, g))
    return [model.to(device).eval() for model in (bc, dynamics, decoder)], (d, a, a_src, reward)


def reference(models, sizes, state, noise):
    """(actions, target states, scores) composed from the public models and cdpc.mpc."""
    bc, dynamics, decoder = models
    _, _, a_src, reward = sizes

    def rollout(start, actions):
        states = [start.expand(actions.shape[0], -1)]
        for t in range(actions.shape[1]):
            states.append(dynamics.predict(states[-1], actions[:, t], member="spread"))
        return torch.stack(states, 1)

    with torch.no_grad():
        states, actions = [state.expand(noise.shape[0], -1)], []
        for t in range(noise.shape[1]):
            actions.append(torch.clamp(bc(states[-1]) + noise[:, t], LOW, HIGH))
            states.append(dynamics.predict(states[-1], actions[-1], member="spread"))
        actions, states = torch.stack(actions, 1), torch.stack(states, 1)
    return actions, states, reference_score(state, actions, rollout, decoder, reward, a_src)


def reference_score(state, actions, rollout, decode, reward, a_src, gamma=GAMMA):
    """Σ_t γ^t r_src(x_t, 0, x_{t+1}) of the decoded rollout, step by step."""
    with torch.no_grad():
        source = decode(rollout(state, actions))
        zero = torch.zeros(actions.shape[0], a_src)
        return sum(gamma ** t * reward(source[:, t], zero, source[:, t + 1]) for t in range(actions.shape[1]))


def make_imagination(models, sizes):
    bc, dynamics, decoder = models
    _, _, a_src, reward = sizes
    return Imagination(bc, dynamics, decoder, reward, a_src, H, gamma=GAMMA, action_low=LOW, action_high=HIGH)


def close(actual, expected):
    torch.testing.assert_close(actual, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", SIZES)
@pytest.mark.parametrize("m", [1, 5, 23])
def test_closed_loop_and_score_equal_the_reference(name, m):
    models, sizes = make_models(name)
    d, a = sizes[:2]
    g = torch.Generator().manual_seed(2)
    state, noise = torch.randn(d, generator=g), 0.4 * torch.randn(m, H, a, generator=g)
    noise[m // 2:, 1:] = 0.0  # rows with noise on the first action only, as the paper's planner
    imagination = make_imagination(models, sizes)
    ref_actions, ref_states, ref_scores = reference(models, sizes, state, noise)

    actions, states, scores = imagination.closed_loop(state, noise)
    assert (actions.shape, states.shape, scores.shape) == ((m, H, a), (m, H + 1, d), (m,))
    close(actions, ref_actions)
    close(states, ref_states)
    close(scores, ref_scores)
    # open loop on the same actions: the same states, so the same scores
    close(imagination.score(state, ref_actions), ref_scores)
    close(imagination.nominal(state), reference(models, sizes, state, torch.zeros(1, H, a))[0][0])


def test_open_loop_scores_arbitrary_sequences_like_the_reference():
    models, sizes = make_models("reacher3")
    bc, dynamics, decoder = models
    d, a, a_src, reward = sizes
    g = torch.Generator().manual_seed(3)
    state, actions = torch.randn(d, generator=g), torch.rand(12, H, a, generator=g) - 0.5

    def rollout(start, actions):
        states = [start.expand(actions.shape[0], -1)]
        for t in range(actions.shape[1]):
            states.append(dynamics.predict(states[-1], actions[:, t], member="spread"))
        return torch.stack(states, 1)

    expected = reference_score(state, actions, rollout, decoder, reward, a_src)
    close(make_imagination(models, sizes).score(state, actions), expected)


def test_a_per_step_state_map_is_scored_like_the_reference():
    """The baselines' MLP state maps run as modules (their inference form): the reference's numbers."""
    (bc, dynamics, _), sizes = make_models("reacher3")
    d, a, a_src, reward = sizes
    g = torch.Generator().manual_seed(5)
    state_map = MLPMap(d, SIZES["reacher3"][2], in_normalizer=normalizer(d, g),
                       out_normalizer=normalizer(SIZES["reacher3"][2], g)).eval()
    models = [bc, dynamics, state_map]
    state, noise = torch.randn(d, generator=g), 0.4 * torch.randn(9, H, a, generator=g)
    ref_actions, ref_states, ref_scores = reference(models, sizes, state, noise)
    actions, states, scores = make_imagination(models, sizes).closed_loop(state, noise)
    close(actions, ref_actions)
    close(scores, ref_scores)
    assert not torch.equal(scores, make_imagination(make_models("reacher3")[0], sizes).closed_loop(state, noise)[2])


def test_closed_loop_actions_respect_the_bounds():
    models, sizes = make_models("reacher3")
    d, a = sizes[:2]
    noise = 3.0 * torch.randn(40, H, a, generator=torch.Generator().manual_seed(4))
    actions, _, scores = make_imagination(models, sizes).closed_loop(torch.randn(d), noise)
    assert actions.min() >= LOW and actions.max() <= HIGH
    assert (actions == LOW).any() and (actions == HIGH).any()  # the noise did push past both bounds
    assert torch.isfinite(scores).all()


def test_per_dimension_bounds():
    models, sizes = make_models("reacher3")
    bc, dynamics, decoder = models
    d, a, a_src, reward = sizes
    low, high = torch.tensor([-0.1, -0.2, -0.3]), torch.tensor([0.1, 0.2, 0.3])
    imagination = Imagination(bc, dynamics, decoder, reward, a_src, H, 1.0, low, high)
    actions, _, _ = imagination.closed_loop(torch.randn(d), 5.0 * torch.randn(9, H, a))
    assert (actions >= low).all() and (actions <= high).all()


def test_refresh_reads_new_weights():
    models, sizes = make_models("reacher3")
    d, a = sizes[:2]
    imagination = make_imagination(models, sizes)
    state, noise = torch.randn(d), torch.zeros(6, H, a)
    before = imagination.closed_loop(state, noise)[2]
    with torch.no_grad():
        models[1].net[0].weight.mul_(1.5)
    close(imagination.closed_loop(state, noise)[2], before)  # a copy: unchanged until refresh
    imagination.refresh()
    close(imagination.closed_loop(state, noise)[2], reference(models, sizes, state, noise)[2])


@pytest.mark.parametrize("bad_state", [torch.zeros(12), torch.zeros(1, 1, 13), torch.zeros(0, 13), [0.0] * 13])
def test_wrong_state_raises(bad_state):
    models, sizes = make_models("reacher3")
    imagination = make_imagination(models, sizes)
    with pytest.raises(ValueError, match="state must be a tensor of shape \\[13\\] or \\[E, 13\\]"):
        imagination.closed_loop(bad_state, torch.zeros(4, H, 3))
    with pytest.raises(ValueError, match="state must be"):
        imagination.nominal(bad_state)


@pytest.mark.parametrize("shape", [(4, H + 1, 3), (4, H, 2), (H, 3), (0, H, 3)])
def test_wrong_noise_or_actions_raise(shape):
    models, sizes = make_models("reacher3")
    imagination = make_imagination(models, sizes)
    with pytest.raises(ValueError, match=f"noise must be a tensor of shape \\[m >= 1, {H}, 3\\]"):
        imagination.closed_loop(torch.zeros(13), torch.zeros(shape))
    with pytest.raises(ValueError, match="actions must be a tensor of shape"):
        imagination.score(torch.zeros(13), torch.zeros(shape))


@pytest.mark.parametrize("m", [1, 7, 50])
def test_episodes_imagined_together_score_as_alone(m):
    """E states at once (lockstep evaluation): each episode's candidates, states and scores are
    those it gets alone, to float tolerance (the batched products may sum in another order)."""
    models, sizes = make_models("reacher3")
    imagination = make_imagination(models, sizes)
    generator = torch.Generator().manual_seed(5)
    states = torch.randn(4, 13, generator=generator)
    noise = 0.3 * torch.randn(4, m, H, 3, generator=generator)
    together = imagination.closed_loop(states, noise)
    assert [tuple(x.shape) for x in together] == [(4, m, H, 3), (4, m, H + 1, 13), (4, m)]
    scored = imagination.score(states, together[0])
    nominal = imagination.nominal(states)
    assert nominal.shape == (4, H, 3)
    for e in range(4):
        for batched, alone in zip(together, imagination.closed_loop(states[e], noise[e])):
            close(batched[e], alone)
        close(scored[e], imagination.score(states[e], together[0][e]))
        close(nominal[e], imagination.nominal(states[e]))
    close(scored, together[2])  # the closed loop's scores are those of its own (clamped) actions
    with pytest.raises(ValueError, match=f"noise must be a tensor of shape \\[4, m >= 1, {H}, 3\\]"):
        imagination.closed_loop(states, noise[:3])


def test_constructor_checks():
    models, sizes = make_models("reacher3")
    bc, dynamics, decoder = models
    with pytest.raises(ValueError, match="horizon"):
        Imagination(bc, dynamics, decoder, reacher_reward, 2, 0, 1.0, LOW, HIGH)
    with pytest.raises(ValueError, match="gamma"):
        Imagination(bc, dynamics, decoder, reacher_reward, 2, H, 0.0, LOW, HIGH)
    with pytest.raises(ValueError, match="action_low must be <= action_high"):
        Imagination(bc, dynamics, decoder, reacher_reward, 2, H, 1.0, 1.0, -1.0)
    with pytest.raises(ValueError, match="scalars or of length 3"):
        Imagination(bc, dynamics, decoder, reacher_reward, 2, H, 1.0, [-1.0, -1.0], HIGH)
    other_decoder = StateDecoder(12, 10).eval()
    with pytest.raises(ValueError, match="decoder reads target states of 12"):
        Imagination(bc, dynamics, other_decoder, reacher_reward, 2, H, 1.0, LOW, HIGH)


def test_drives_the_planners():
    """As RandomShooting's proposal and as CEM's ScoreFn: plans inside the bounds."""
    models, sizes = make_models("reacher3")
    d, a = sizes[:2]
    imagination, state = make_imagination(models, sizes), torch.randn(d)
    low, high = torch.full((a,), LOW), torch.full((a,), HIGH)
    shooting = mpc.RandomShooting(H, 17, low, high, noise_std=0.1, noise_on="first", seed=0)
    proposed = {}

    def propose(noise):
        proposed["actions"], _, proposed["scores"] = imagination.closed_loop(state, noise)
        return proposed["actions"]

    first = shooting.plan(None, lambda candidates: imagination.score(state, candidates), propose)
    assert torch.equal(first, proposed["actions"][proposed["scores"].argmax(), 0])
    cem = mpc.CEM(H, 16, LOW, HIGH, elites=4, iterations=2, init_std=0.3, seed=0)
    first = cem.plan(imagination.nominal(state), lambda candidates: imagination.score(state, candidates))
    assert first.shape == (a,) and (first >= LOW).all() and (first <= HIGH).all()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_equals_cpu():
    cpu_models, sizes = make_models("reacher3")
    cuda_models, _ = make_models("reacher3", device="cuda")
    state, noise = torch.randn(sizes[0]), 0.3 * torch.randn(11, H, sizes[1])
    expected = make_imagination(cpu_models, sizes).closed_loop(state, noise)
    actual = make_imagination(cuda_models, sizes).closed_loop(state.cuda(), noise.cuda())
    for x, y in zip(actual, expected):
        torch.testing.assert_close(x.cpu(), y, rtol=1e-4, atol=1e-4)


def test_subnormal_weights_are_flushed_to_zero():
    """Trained dynamics hold subnormal weights (weight decay on dead units), ~10x slower on x86."""
    from cdpc.models.normalizer import inference_copy

    tiny = torch.finfo(torch.float32).tiny
    weights = torch.tensor([tiny / 4, -tiny / 8, tiny, -0.5, 0.0, 3.0])
    assert inference_copy(weights, torch.device("cpu")).tolist() == [0.0, 0.0, tiny, -0.5, 0.0, 3.0]
    assert inference_copy(weights, torch.device("cpu"), flush_subnormal=False).tolist() == weights.tolist()
