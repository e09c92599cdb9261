"""Planners on toy scores: best sequence found, bounds, determinism, one score call per iteration."""

from __future__ import annotations

import pytest
import torch

from cdpc import mpc

H, A = 6, 2


def quadratic_score(target: torch.Tensor):
    """score = -|actions - target|², maximal (0) at the target sequence; counts its calls."""

    def score(actions: torch.Tensor) -> torch.Tensor:
        score.calls += 1
        score.batch_sizes.append(actions.shape[0])
        return -(actions - target).square().sum((-2, -1))

    score.calls, score.batch_sizes = 0, []
    return score


@pytest.fixture
def target():
    return torch.linspace(-0.6, 0.6, H * A).reshape(H, A)


def planners(samples=64, iterations=4, seed=0):
    return {
        "rs": mpc.RandomShooting(H, samples * iterations, -1.0, 1.0, noise_std=0.5, noise_on="all", seed=seed),
        "cem": mpc.CEM(H, samples, elites=8, iterations=iterations, alpha=0.1, init_std=0.5, seed=seed),
        "mppi": mpc.MPPI(H, samples, temperature=0.05, noise_std=0.3, iterations=iterations, seed=seed),
    }


def test_random_shooting_returns_first_action_of_argmax_candidate(target):
    planner = mpc.RandomShooting(H, 100, -1.0, 1.0, noise_std=0.3, noise_on="all", seed=1)
    score = quadratic_score(target)
    action = planner.plan(torch.zeros(H, A), score)
    best = planner.last_candidates[score(planner.last_candidates).argmax()]
    assert torch.equal(action, best[0])
    assert torch.equal(planner.last_scores.max(), score(best[None])[0])


def test_noise_on_first_perturbs_only_the_first_action():
    planner = mpc.RandomShooting(H, 20, -1.0, 1.0, noise_std=0.01, noise_on="first")
    nominal = torch.full((H, A), 0.2)
    planner.plan(nominal, quadratic_score(torch.zeros(H, A)))
    candidates = planner.last_candidates
    assert torch.equal(candidates[:, 1:], nominal[1:].expand(20, -1, -1))
    assert (candidates[:, 0] != nominal[0]).any()


def test_random_shooting_with_caller_sampled_sequences(target):
    pool = torch.rand(30, H, A) * 2 - 1
    pool[17] = target
    planner = mpc.RandomShooting(H, 30)
    action = planner.plan(None, quadratic_score(target), sample_sequences=lambda n: pool[:n])
    assert torch.equal(action, target[0])


@pytest.mark.parametrize("name", ["rs", "cem", "mppi"])
def test_every_planner_finds_the_target_nearly(name, target):
    planner = planners()[name]
    score = quadratic_score(target)
    action = planner.plan(torch.zeros(H, A), score)
    assert action.shape == (A,)
    # the nominal (zeros) scores -|target|^2 = -2.2; blind sampling in 12 dimensions improves
    # on it, the iterative optimisers get close to the optimum 0
    value = score(planner.last_plan[None]).item()
    if name == "rs":
        assert value > -2.0
    else:
        assert value > -0.5
        assert torch.allclose(action, target[0], atol=0.4)


def test_cem_and_mppi_beat_random_shooting_at_equal_sample_budget(target):
    results = {}
    for name in ("rs", "cem", "mppi"):
        values = []
        for seed in range(3):
            planner = planners(seed=seed)[name]
            score = quadratic_score(target)
            planner.plan(torch.zeros(H, A), score)
            assert sum(score.batch_sizes) == 256  # equal budgets
            values.append(score(planner.last_plan[None]).item())
        results[name] = sum(values) / len(values)
    assert results["cem"] > results["rs"] and results["mppi"] > results["rs"], results


@pytest.mark.parametrize("name", ["rs", "cem", "mppi"])
def test_score_called_once_per_iteration_with_the_whole_batch(name, target):
    planner = planners(samples=16, iterations=3)[name]
    score = quadratic_score(target)
    planner.plan(torch.zeros(H, A), score)
    expected = [48] if name == "rs" else [16, 16, 16]
    assert score.batch_sizes == expected


@pytest.mark.parametrize("name", ["rs", "cem", "mppi"])
def test_bounds_are_respected(name):
    low, high = torch.tensor([-0.2, 0.0]), torch.tensor([0.1, 0.5])
    kinds = {
        "rs": mpc.RandomShooting(H, 64, low, high, noise_std=2.0, noise_on="all"),
        "cem": mpc.CEM(H, 64, 8, 3, init_std=2.0, action_low=low, action_high=high),
        "mppi": mpc.MPPI(H, 64, noise_std=2.0, iterations=3, action_low=low, action_high=high),
    }
    planner = kinds[name]
    seen = []

    def score(actions):
        seen.append(actions)
        return -(actions - 5.0).square().sum((-2, -1))  # pulls everything out of the box

    for _ in range(2):
        action = planner.plan(torch.full((H, A), 3.0), score)
        assert (action >= low).all() and (action <= high).all()
    for actions in seen:
        assert (actions >= low).all() and (actions <= high).all()


@pytest.mark.parametrize("name", ["rs", "cem", "mppi"])
def test_deterministic_for_a_seed_and_different_across_seeds(name, target):
    def run(seed):
        planner = planners(samples=16, iterations=2, seed=seed)[name]
        return torch.stack([planner.plan(torch.zeros(H, A), quadratic_score(target)) for _ in range(3)])

    assert torch.equal(run(3), run(3))
    assert not torch.equal(run(3), run(4))


def test_warm_start_shifts_the_previous_plan(target):
    planner = mpc.CEM(H, 4, 1, 1, init_std=1e-6)
    nominal = torch.zeros(H, A)
    planner.plan(nominal, quadratic_score(target))
    first = planner.last_plan.clone()
    assert torch.equal(planner._warm_start(nominal), torch.cat([first[1:], nominal[-1:]]))
    planner.reset()
    assert planner.last_plan is None and torch.equal(planner._warm_start(nominal), nominal)
    # random shooting searches around the fresh nominal each step, as in the paper
    rs = mpc.RandomShooting(H, 4)
    rs.plan(nominal, quadratic_score(target))
    assert torch.equal(rs._warm_start(nominal + 0.1), nominal + 0.1)


def test_wrong_shapes_raise_value_errors(target):
    planner = mpc.CEM(H, 8, 2, 1, action_low=[-1.0, -1.0], action_high=[1.0, 1.0])
    score = quadratic_score(target)
    with pytest.raises(ValueError, match="horizon"):
        planner.plan(torch.zeros(H + 1, A), score)
    with pytest.raises(ValueError, match="shape"):
        planner.plan(torch.zeros(H * A), score)
    with pytest.raises(ValueError, match="action dim"):
        planner.plan(torch.zeros(H, A + 1), score)
    with pytest.raises(ValueError, match="score_fn must return"):
        planner.plan(torch.zeros(H, A), lambda actions: actions.sum(-1))
    with pytest.raises(ValueError, match="sample_sequences"):
        mpc.RandomShooting(H, 8).plan(None, score, sample_sequences=lambda n: torch.zeros(n, H + 1, A))
    with pytest.raises(ValueError, match="elites"):
        mpc.CEM(H, 4, elites=5)
    with pytest.raises(ValueError, match="noise_on"):
        mpc.RandomShooting(H, 4, noise_on="last")


def test_nan_scores_never_win(target):
    planner = mpc.RandomShooting(H, 10, noise_std=0.5, noise_on="all")

    def score(actions):
        values = -(actions - target).square().sum((-2, -1))
        values[: 9] = float("nan")
        return values

    planner.plan(torch.zeros(H, A), score)
    assert torch.equal(planner.last_plan, planner.last_candidates[9])


def test_closed_loop_proposal_feeds_perturbed_states_to_the_policy():
    # 1-d integrator, policy a = -s: the noise on the first action changes every later action
    proposal = mpc.closed_loop_proposal(
        torch.tensor([1.0]), policy=lambda s: -s, step=lambda s, a: s + a, horizon=3, noise_std=0.1,
        generator=torch.Generator().manual_seed(0))
    sequences = proposal(5)
    assert sequences.shape == (5, 3, 1)
    first = sequences[:, 0, 0]
    assert torch.allclose(sequences[:, 1, 0], -(1.0 + first))  # a1 = -s1 = -(s0 + a0)
    assert first.std() > 0


def test_cross_domain_score_is_the_source_return_of_the_decoded_rollout():
    d_tar, d_src, a_src = 3, 2, 4

    def rollout(state, actions):  # s_{t+1} = s_t + pad(a_t)
        steps = torch.nn.functional.pad(actions, (0, d_tar - actions.shape[-1]))
        return torch.cat([state.expand(actions.shape[0], 1, -1), state + steps.cumsum(1)], dim=1)

    def decode(traj):
        return traj[..., :d_src] * 2.0

    received = {}

    def source_reward(states, actions, next_states):
        received["actions"] = actions
        return next_states.sum(-1) - actions.square().sum(-1)

    state = torch.tensor([0.5, -0.5, 0.0])
    actions = torch.rand(7, 4, 2)
    gamma = 0.9
    score = mpc.cross_domain_score(state, rollout, decode, source_reward, a_src, gamma)(actions)

    source = decode(rollout(state, actions))
    expected = sum(gamma ** t * source[:, t + 1].sum(-1) for t in range(4))
    assert torch.allclose(score, expected)
    assert received["actions"].shape == (7, 4, a_src) and not received["actions"].any()
    with pytest.raises(ValueError, match="rollout must return"):
        mpc.cross_domain_score(state, lambda s, a: a, decode, source_reward, a_src)(actions)


def test_cross_domain_score_drives_a_planner_with_a_real_source_reward():
    from cdpc.envs.source_rewards import reacher_reward

    # target = source (identity decoder): fingertip-target vector moves with the actions
    def rollout(state, actions):
        delta = torch.zeros(*actions.shape[:2], 10)
        delta[..., 8:10] = actions * 0.1
        return torch.cat([state.expand(actions.shape[0], 1, -1), state + delta.cumsum(1)], dim=1)

    state = torch.zeros(10)
    state[8:10] = torch.tensor([0.3, -0.2])
    score = mpc.cross_domain_score(state, rollout, lambda x: x, reacher_reward, source_action_dim=2)
    action = mpc.CEM(5, 64, 8, 4, init_std=0.5).plan(torch.zeros(5, 2), score)
    # reducing |fingertip - target| means moving against the offset
    assert action[0] < 0 and action[1] > 0


def test_closed_loop_proposal_rollout_reuses_the_sampled_states():
    calls = []

    def step(s, a):
        calls.append(s.shape[0])
        return s + a

    state = torch.tensor([1.0])
    proposal = mpc.closed_loop_proposal(state, lambda s: -0.5 * s, step, horizon=3, noise_std=0.1,
                                        generator=torch.Generator().manual_seed(0))
    actions = proposal(4)
    sampled_steps = len(calls)
    states = proposal.rollout(state, actions.clone())  # same actions: cached, no model call
    assert len(calls) == sampled_steps and states.shape == (4, 4, 1)
    assert torch.allclose(states[:, 1:, 0], 1.0 + actions[..., 0].cumsum(1))
    other = proposal.rollout(state, actions + 1.0)  # different actions: rolled again
    assert len(calls) == sampled_steps + 3
    assert torch.allclose(other[:, 1:, 0], 1.0 + (actions[..., 0] + 1.0).cumsum(1))


def _agent(planner_name: str, seed: int = 0):
    from cdpc.envs.source_rewards import reacher_reward
    from cdpc.models import BCPolicy, EnsembleDynamics, StateDecoder

    torch.manual_seed(0)
    low, high = -torch.ones(3), torch.ones(3)
    planner = mpc.make_planner(planner_name, horizon=5, samples=16, action_low=low, action_high=high, seed=seed,
                               iterations=2, elites=4)
    return mpc.CrossDomainMPC(planner, BCPolicy(13, 3), EnsembleDynamics(13, 3, members=3, hidden=16, layers=2),
                              StateDecoder(13, 10, hidden=16), reacher_reward, 2, noise_std=0.3, noise_on="all")


@pytest.mark.parametrize("name", mpc.PLANNERS)
def test_the_agent_acts_within_bounds_and_reproducibly(name):
    import numpy as np

    obs = np.linspace(-1, 1, 13).astype(np.float32)
    agent = _agent(name)
    agent.reset(5)
    first = [agent(obs) for _ in range(3)]
    assert all(a.shape == (3,) and (np.abs(a) <= 1).all() for a in first)
    agent.reset(5)
    assert np.array_equal(first, [agent(obs) for _ in range(3)])


def test_the_paper_agent_executes_the_first_action_of_its_best_candidate():
    agent = _agent("random_shooting")
    agent.reset(1)
    action = agent.plan(torch.linspace(-1, 1, 13))
    planner = agent.planner
    best = planner.last_candidates[planner.last_scores.argmax()]
    assert torch.equal(action, best[0])
    assert planner.last_candidates.shape == (16, 5, 3)
    assert planner.last_candidates.std(0).min() > 0  # noise on every action: the candidates differ


def test_make_planner_names():
    assert set(mpc.PLANNERS) == {"random_shooting", "cem", "mppi"}
    with pytest.raises(ValueError, match="planner must be one of"):
        mpc.make_planner("ilqr", horizon=2, samples=2, action_low=-1, action_high=1, seed=0)
