"""Planners on toy scores: best sequence found, bounds, determinism, one score call per iteration;
the agent: closed-loop candidates from the planner's own noise, plans reproducible for a seed."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from cdpc import config, mpc

H, A = 6, 2
BOX = (-1.0, 1.0)


def rs(samples, low=-1.0, high=1.0, *, noise_std=0.5, noise_on="all", seed=0):
    return mpc.RandomShooting(H, samples, low, high, noise_std=noise_std, noise_on=noise_on, seed=seed)


def cem(samples, elites, iterations, low=-1.0, high=1.0, *, init_std=0.5, seed=0, **kwargs):
    return mpc.CEM(H, samples, low, high, elites=elites, iterations=iterations, init_std=init_std, seed=seed, **kwargs)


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
        "rs": rs(samples * iterations, seed=seed),
        "cem": cem(samples, 8, iterations, alpha=0.1, seed=seed),
        "mppi": mpc.MPPI(H, samples, *BOX, temperature=0.05, noise_std=0.3, iterations=iterations, seed=seed),
    }


def test_random_shooting_returns_first_action_of_argmax_candidate(target):
    planner = rs(100, noise_std=0.3, seed=1)
    score = quadratic_score(target)
    action = planner.plan(torch.zeros(H, A), score)
    best = planner.last_candidates[score(planner.last_candidates).argmax()]
    assert torch.equal(action, best[0])
    assert torch.equal(planner.last_scores.max(), score(best[None])[0])


def test_noise_on_first_perturbs_only_the_first_action():
    planner = rs(20, noise_std=0.01, noise_on="first")
    nominal = torch.full((H, A), 0.2)
    planner.plan(nominal, quadratic_score(torch.zeros(H, A)))
    candidates = planner.last_candidates
    assert torch.equal(candidates[:, 1:], nominal[1:].expand(20, -1, -1))
    assert (candidates[:, 0] != nominal[0]).any()


def test_random_shooting_with_proposed_candidates(target):
    """propose turns the planner's noise into candidates; the best is chosen by the score."""
    pool = torch.rand(30, H, A) * 2 - 1
    pool[17] = target
    planner = rs(30, [-1.0, -1.0], [1.0, 1.0], noise_std=0.2, noise_on="first", seed=3)
    received = []
    action = planner.plan(None, quadratic_score(target), propose=lambda noise: received.append(noise) or pool)
    assert torch.equal(action, target[0])
    (noise,) = received
    assert noise.shape == (30, H, A) and noise[:, 0].std() > 0.1 and not noise[:, 1:].any()
    # the noise is the planner's own: its seed fixes it
    again = []
    rs(30, [-1.0, -1.0], [1.0, 1.0], noise_std=0.2, noise_on="first", seed=3).plan(
        None, quadratic_score(target), propose=lambda noise: again.append(noise) or pool)
    assert torch.equal(again[0], noise)


def test_a_nominal_function_is_called_only_by_planners_that_search_around_it(target):
    calls = []

    def nominal():
        calls.append(1)
        return torch.zeros(H, A)

    rs(8, [-1.0, -1.0], [1.0, 1.0]).plan(nominal, quadratic_score(target), propose=lambda noise: noise)
    assert calls == []
    cem(8, 2, 1).plan(nominal, quadratic_score(target), propose=lambda noise: noise)
    assert calls == [1]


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
        "rs": rs(64, low, high, noise_std=2.0),
        "cem": cem(64, 8, 3, low, high, init_std=2.0),
        "mppi": mpc.MPPI(H, 64, low, high, temperature=1.0, noise_std=2.0, iterations=3, seed=0),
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
    planner = cem(4, 1, 1, init_std=1e-6)
    nominal = torch.zeros(H, A)
    planner.plan(nominal, quadratic_score(target))
    first = planner.last_plan.clone()
    assert torch.equal(planner._warm_start(nominal), torch.cat([first[1:], nominal[-1:]]))
    planner.reset()
    assert planner.last_plan is None and torch.equal(planner._warm_start(nominal), nominal)
    # random shooting searches around the fresh nominal each step, as in the paper
    shooting = rs(4)
    shooting.plan(nominal, quadratic_score(target))
    assert torch.equal(shooting._warm_start(nominal + 0.1), nominal + 0.1)


def test_wrong_shapes_raise_value_errors(target):
    planner = cem(8, 2, 1, [-1.0, -1.0], [1.0, 1.0])
    score = quadratic_score(target)
    with pytest.raises(ValueError, match="horizon"):
        planner.plan(torch.zeros(H + 1, A), score)
    with pytest.raises(ValueError, match="shape"):
        planner.plan(torch.zeros(H * A), score)
    with pytest.raises(ValueError, match="action dim"):
        planner.plan(torch.zeros(H, A + 1), score)
    with pytest.raises(ValueError, match="score_fn must return"):
        planner.plan(torch.zeros(H, A), lambda actions: actions.sum(-1))
    with pytest.raises(ValueError, match="propose must return"):
        rs(8, [-1.0, -1.0], [1.0, 1.0]).plan(None, score, propose=lambda noise: torch.zeros(8, H + 1, A))
    with pytest.raises(ValueError, match="per-dimension action bounds"):
        rs(8).plan(None, score, propose=lambda noise: noise)
    with pytest.raises(ValueError, match="nominal sequence or propose"):
        rs(8).plan(None, score)
    with pytest.raises(ValueError, match="elites"):
        cem(4, 5, 1)
    with pytest.raises(ValueError, match="noise_on"):
        rs(4, noise_on="last")


def test_nan_scores_never_win(target):
    planner = rs(10)

    def score(actions):
        values = -(actions - target).square().sum((-2, -1))
        values[: 9] = float("nan")
        return values

    planner.plan(torch.zeros(H, A), score)
    assert torch.equal(planner.last_plan, planner.last_candidates[9])


def _agent(planner_name: str, seed: int = 0):
    from cdpc.envs.source_rewards import reacher_reward
    from cdpc.models import BCPolicy, EnsembleDynamics, StateDecoder

    torch.manual_seed(0)
    low, high = -torch.ones(3), torch.ones(3)
    planner = mpc.make_planner(planner_name, SETTINGS, action_low=low, action_high=high, seed=seed)
    return mpc.CrossDomainMPC(planner, BCPolicy(13, 3), EnsembleDynamics(13, 3, members=3, hidden=16, layers=2),
                              StateDecoder(13, 10, hidden=16), reacher_reward, 2)


SETTINGS = config.MPCParams(horizon=5, samples=16, noise_std=0.3, noise_on="all", iterations=2, elites=4,
                            init_std=0.3, temperature=1.0)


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


def test_the_agents_candidates_are_its_planners_noise_through_the_imagination():
    agent = _agent("random_shooting")
    agent.reset(2)
    state = torch.linspace(-1, 1, 13)
    agent.plan(state)
    planner = agent.planner
    noise = 0.3 * torch.randn((16, 5, 3), generator=torch.Generator().manual_seed(2))
    actions, _, scores = agent.imagination.closed_loop(state, noise)
    assert torch.equal(planner.last_candidates, actions) and torch.equal(planner.last_scores, scores)


def test_make_planner_reads_the_mpc_section_whole():
    """Each planner gets its keys from the section (config.PLANNER_KEYS), none from a code default."""
    built = {name: mpc.make_planner(name, SETTINGS, action_low=-1.0, action_high=1.0, seed=0) for name in mpc.PLANNERS}
    assert (built["random_shooting"].samples, built["random_shooting"].noise_std, built["random_shooting"].noise_on) \
        == (16, 0.3, "all")
    assert (built["cem"].elites, built["cem"].iterations, built["cem"].init_std) == (4, 2, 0.3)
    assert (built["mppi"].temperature, built["mppi"].noise_std, built["mppi"].iterations) == (1.0, 0.3, 2)
    other = dataclasses.replace(SETTINGS, horizon=7, noise_std=0.05, init_std=0.2)
    assert mpc.make_planner("random_shooting", other, action_low=-1.0, action_high=1.0, seed=0).noise_std == 0.05
    assert mpc.make_planner("cem", other, action_low=-1.0, action_high=1.0, seed=0).horizon == 7
    assert set(mpc.PLANNERS) == {"random_shooting", "cem", "mppi"}
    with pytest.raises(ValueError, match="planner must be one of"):
        mpc.make_planner("ilqr", SETTINGS, action_low=-1, action_high=1, seed=0)
