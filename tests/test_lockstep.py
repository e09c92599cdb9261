"""Lockstep evaluation (cdpc.rollouts, cdpc.mpc.plan_lockstep): an episode run beside others is
the episode run alone. Its candidate scores agree to float tolerance (batched products may sum
in another order) and it takes the same actions, for every planner, also when the episodes
end at different steps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from cdpc import config, evaluate, mpc, rollouts
from cdpc.envs.source_rewards import reacher_reward
from cdpc.models import BCPolicy, EnsembleDynamics, StateDecoder

D, A, HORIZON = 13, 3, 5
SETTINGS = config.MPCParams(horizon=HORIZON, samples=16, noise_std=0.3, noise_on="all", iterations=2, elites=4,
                            init_std=0.3, temperature=1.0)
SEEDS = [11, 12, 13, 14]


def agent(planner: str) -> mpc.CrossDomainMPC:
    torch.manual_seed(0)
    low, high = -torch.ones(A), torch.ones(A)
    return mpc.CrossDomainMPC(mpc.make_planner(planner, SETTINGS, action_low=low, action_high=high, seed=0),
                              BCPolicy(D, A), EnsembleDynamics(D, A, members=3, hidden=16, layers=2),
                              StateDecoder(D, 10, hidden=16), reacher_reward, 2)


@pytest.mark.parametrize("planner", mpc.PLANNERS)
def test_an_episode_plans_alone_as_in_the_batch(planner):
    together, alone = agent(planner), [agent(planner) for _ in SEEDS]
    together.reset(SEEDS)
    for single, seed in zip(alone, SEEDS):
        single.reset(seed)
    states = torch.randn(len(SEEDS), D, generator=torch.Generator().manual_seed(1))
    for step in range(3):  # later steps: CEM and MPPI warm-start from their previous plan
        episodes = [0, 1, 2, 3] if step < 2 else [1, 3]  # then two episodes have ended
        actions = together.plan(states[episodes], episodes)
        for row, e in enumerate(episodes):
            action = alone[e].plan(states[e])
            torch.testing.assert_close(actions[row], action, rtol=1e-5, atol=1e-6)
            if planner == "random_shooting":
                batched, single = together.planners[e], alone[e].planner
                torch.testing.assert_close(batched.last_scores, single.last_scores, rtol=1e-5, atol=1e-5)
                assert int(batched.last_scores.argmax()) == int(single.last_scores.argmax())
        states = states + 0.1


class ToyEnv:
    """Observations of the agent's size, reward −|a|², an episode of 2–4 steps (set by its seed)."""

    def reset(self, seed):
        self.t, self.length = 0, 2 + seed % 3
        self.state = np.random.default_rng(seed).normal(size=D).astype(np.float32)
        return self.state, {}

    def step(self, action):
        self.t += 1
        self.state = (0.9 * self.state + 0.1 * np.resize(action, D)).astype(np.float32)
        return self.state, -float(np.square(action).sum()), False, self.t >= self.length, {}

    def close(self):
        pass


@pytest.mark.parametrize("planner", mpc.PLANNERS)
def test_lockstep_returns_equal_one_episode_at_a_time(planner):
    lockstep = rollouts.episode_returns(agent(planner), ToyEnv, SEEDS)
    policy = agent(planner)
    one_by_one = [rollouts.sequential_returns(policy, ToyEnv(), [seed])[0] for seed in SEEDS]
    np.testing.assert_allclose(lockstep, one_by_one, rtol=1e-5)


def test_lockstep_returns_of_the_reference_policies_are_exact():
    random = evaluate.RandomPolicy([-1.0] * A, [1.0] * A)
    for policy in (random, evaluate.zero_policy(A)):
        lockstep = rollouts.episode_returns(policy, ToyEnv, SEEDS)
        assert np.array_equal(lockstep, [rollouts.sequential_returns(policy, ToyEnv(), [s])[0] for s in SEEDS])


def test_a_lockstep_policy_only_acts_for_running_episodes():
    class Recording(rollouts.LockstepPolicy):
        def reset(self, seeds):
            self.seeds, self.calls = list(seeds), []

        def act(self, observations, episodes):
            self.calls.append(list(episodes))
            return np.zeros((len(episodes), A))

    policy = Recording()
    rollouts.episode_returns(policy, ToyEnv, [0, 1, 2])  # lengths 2, 3, 4
    assert policy.seeds == [0, 1, 2]
    assert policy.calls == [[0, 1, 2], [0, 1, 2], [1, 2], [2]]
    with pytest.raises(ValueError, match="episodes must be positive"):
        rollouts.episode_returns(policy, ToyEnv, [])


def test_planners_of_different_kinds_cannot_plan_together():
    rs = mpc.make_planner("random_shooting", SETTINGS, action_low=-1.0, action_high=1.0, seed=0)
    cem = mpc.make_planner("cem", SETTINGS, action_low=-1.0, action_high=1.0, seed=0)
    with pytest.raises(ValueError, match="one kind"):
        mpc.plan_lockstep([rs, cem], torch.zeros(2, HORIZON, A), lambda c: -c.square().sum((-2, -1)))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_lockstep_on_cuda_plans_as_on_the_cpu():
    """The same code on a GPU: the planners' noise is drawn on the CPU, so the plans agree."""
    on_cpu, on_cuda = agent("random_shooting"), agent("random_shooting")
    on_cuda.imagination.dynamics.to("cuda")
    on_cuda = mpc.CrossDomainMPC(on_cuda.planner, on_cuda.imagination.bc.to("cuda"), on_cuda.imagination.dynamics,
                                 on_cuda.imagination.decoder.to("cuda"), reacher_reward, 2)
    for policy in (on_cpu, on_cuda):
        policy.reset(SEEDS)
    states = torch.randn(len(SEEDS), D, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(on_cuda.plan(states.cuda()).cpu(), on_cpu.plan(states), rtol=1e-4, atol=1e-5)


def test_planners_with_other_settings_cannot_plan_together():
    small = mpc.make_planner("cem", SETTINGS, action_low=-1.0, action_high=1.0, seed=0)
    large = mpc.make_planner("cem", dataclasses.replace(SETTINGS, samples=32), action_low=-1.0, action_high=1.0,
                             seed=0)
    with pytest.raises(ValueError, match="same settings"):
        mpc.plan_lockstep([small, large], torch.zeros(2, HORIZON, A), lambda c: -c.square().sum((-2, -1)))


def test_a_fresh_planner_keeps_nothing_of_another_episode():
    planner = mpc.make_planner("random_shooting", SETTINGS, action_low=-torch.ones(A), action_high=torch.ones(A),
                               seed=0)
    planner.plan(torch.zeros(HORIZON, A), lambda c: -c.square().sum((-2, -1)))
    copy = planner.fresh(7)
    assert copy.last_candidates is None and copy.last_plan is None and copy.seed == 7 and planner.seed == 0
    assert planner.last_candidates is not None  # the original is untouched


@pytest.fixture(scope="module")
def sac_expert():
    """An untrained SB3 SAC on Reacher-3joints: only that it acts the same in a batch matters."""
    from stable_baselines3 import SAC

    from cdpc.envs import make_env

    env = make_env("cdpc/Reacher-3joints-v0")
    try:
        return SAC("MlpPolicy", env, seed=0, learning_starts=0, buffer_size=10, device="cpu")
    finally:
        env.close()


def test_the_stateless_and_mapped_baselines_act_in_lockstep_as_alone(sac_expert):
    """SB3's predict and the mapped source policy on a batch of episodes, down to one left."""
    from cdpc.baselines.correspondence import MappedSourcePolicy
    from cdpc.experts import expert_policy
    from cdpc.models import MLPMap

    torch.manual_seed(0)
    mapped = MappedSourcePolicy(sac_expert, MLPMap(D, D, hidden=(8,)),
                                MLPMap(A, A, hidden=(8,), low=-np.ones(A), high=np.ones(A)))
    for policy in (expert_policy(sac_expert, deterministic=True), mapped):
        lockstep = rollouts.episode_returns(policy, ToyEnv, [0, 1, 2, 5])  # 2, 3, 4 and 4 steps
        alone = [rollouts.sequential_returns(policy, ToyEnv(), [seed])[0] for seed in (0, 1, 2, 5)]
        np.testing.assert_allclose(lockstep, alone, rtol=1e-5)


def test_the_naive_policy_keeps_one_history_per_episode(sac_expert):
    from cdpc.baselines.naive_cdpc import NaivePolicy
    from cdpc.models import MLPMap

    torch.manual_seed(0)
    policy = NaivePolicy(sac_expert, StateDecoder(D, D, hidden=8),
                         MLPMap(A, A, hidden=(8,), low=-np.ones(A), high=np.ones(A)))
    lockstep = rollouts.episode_returns(policy, ToyEnv, [0, 1, 2, 5])
    alone = [rollouts.sequential_returns(policy, ToyEnv(), [seed])[0] for seed in (0, 1, 2, 5)]
    np.testing.assert_allclose(lockstep, alone, rtol=1e-5)


def test_evaluation_takes_its_share_of_cores_from_omp_num_threads(monkeypatch):
    """A runner of parallel stages sets OMP_NUM_THREADS; without it, the process's own cores."""
    import os

    from cdpc.threads import available_cores

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert available_cores() == 1
    for unset in ("", "0", "two"):
        monkeypatch.setenv("OMP_NUM_THREADS", unset)
        assert available_cores() == len(os.sched_getaffinity(0))
