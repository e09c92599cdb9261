"""Every env family goes through experts and data at smoke scale (the paper profile's tasks).

The pipeline runs reacher-3joints by default; these check the same library calls on one
source and one target of the other families: HalfCheetah, Walker2d and robosuite.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdpc import data as datasets, experts
from cdpc.envs import make_env

TINY_SAC = experts.SACSettings(buffer_size=2000, learning_starts=50, batch_size=32, net_arch=(32, 32))


@pytest.mark.parametrize(
    "env_id, role, transitions",
    [
        ("cdpc/HalfCheetah-obsreward-v0", "source", 300),
        ("cdpc/HalfCheetah-3legs-v0", "target", 300),
        ("cdpc/Walker2d-head-v0", "target", 300),
        ("cdpc/HalfCheetah-stand-v0", "target", 300),
        ("cdpc/IIWA-Lift-v0", "target", 120),
        ("cdpc/Panda-Stack-v0", "source", 120),
    ],
)
def test_expert_and_dataset_for_every_family(tmp_path, env_id, role, transitions):
    # Short episodes keep evaluation cheap: robosuite's horizon and gymnasium's time limit.
    kwargs = {"horizon": 40} if "Panda" in env_id or "IIWA" in env_id else {"max_episode_steps": 40}
    report = experts.train_expert(env_id, 100, tmp_path / "expert", sac=TINY_SAC, seed=0, eval_every=100,
                                  eval_episodes=1, checkpoint_every=100, progress=False, env_kwargs=kwargs)
    assert report.steps == 100 and np.isfinite(report.return_mean)
    policy = experts.expert_policy(experts.load_expert(tmp_path / "expert" / "expert.zip"), deterministic=False, seed=0)
    episodes = datasets.collect_episodes(env_id, policy, transitions=transitions, expert_ratio=0.5, seed=0,
                                         progress=False, env_kwargs=kwargs)
    assert sum(e.length for e in episodes) == transitions
    metadata = {"domain": role, "params": {"transitions": transitions}}
    datasets.write_dataset(tmp_path / "data", episodes, env_id=env_id, metadata=metadata)
    obs_dim = make_env(env_id, **kwargs).observation_space.shape[0]
    if role == "target":
        view = datasets.load_learner_dataset(tmp_path / "data", expected_metadata=metadata)
        assert view.transitions.states.shape == (transitions, obs_dim)
        assert len(datasets.true_returns(tmp_path / "data")) == view.n_episodes
    else:
        source = datasets.load_source_dataset(tmp_path / "data", expected_metadata=metadata)
        assert source.rewards.shape == (transitions,)
