"""Every env of every task goes through experts and data at smoke scale.

The default pipeline runs the Reacher family; the paper profile adds HalfCheetah,
Walker2d and robosuite envs. These check the same library calls on every one of them,
with short episodes and a tiny SAC.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdpc import config, data as datasets, experts
from cdpc.envs import ENV_IDS
from conftest import section

TINY_SAC = section("experts.sac", buffer_size=2000, learning_starts=30, batch_size=32, net_arch=[32, 32])


@pytest.mark.parametrize("key", list(ENV_IDS))
def test_expert_and_dataset_for_every_env(tmp_path, key):
    env_id = ENV_IDS[key]
    role = "source" if key in config.SOURCE_ENVS else "target"
    robosuite = "Panda" in key or "IIWA" in key
    transitions = 120 if robosuite else 300
    # Short episodes keep evaluation cheap: robosuite's horizon and gymnasium's time limit.
    kwargs = {"horizon": 40} if robosuite else {"max_episode_steps": 40}
    report = experts.train_expert(env_id, 60, tmp_path / "expert", sac=TINY_SAC, seed=0, eval_every=60,
                                  eval_episodes=1, checkpoint_every=60, progress=False, env_kwargs=kwargs)
    assert report.steps == 60 and np.isfinite(report.return_mean)
    expert = experts.load_expert(tmp_path / "expert" / "expert.zip")
    policy = experts.expert_policy(expert, deterministic=False, seed=0)
    episodes = datasets.collect_episodes(env_id, policy, transitions=transitions, expert_ratio=0.5, seed=0,
                                         progress=False, env_kwargs=kwargs)
    assert sum(e.length for e in episodes) == transitions
    metadata = {"domain": role, "params": {"transitions": transitions}}
    datasets.write_dataset(tmp_path / "data", episodes, env_id=env_id, metadata=metadata)
    obs_dim = expert.observation_space.shape[0]  # the env's, as SAC saw it
    if role == "target":
        view = datasets.load_learner_dataset(tmp_path / "data", expected_metadata=metadata)
        assert view.transitions.states.shape == (transitions, obs_dim)
        assert len(datasets.true_returns(tmp_path / "data")) == view.n_episodes
    else:
        source = datasets.load_source_dataset(tmp_path / "data", expected_metadata=metadata)
        assert source.rewards.shape == (transitions,)
