"""The reward firewall by behaviour, stage by stage: zeroing D_tar's stored rewards after the
labels were made changes no byte that a reward-free stage writes.

tests/test_data.py scans the code for the names of the reward readers, and checks the
library's learners on zeroed rewards; this runs the pipeline's own notebooks (smoke profile,
reacher-3joints), so a stage that reached the rewards by any road (a name the scan does not
know, a direct file read) fails here. Its reference is the shared smoke pipeline's run of those
stages; here they run once more in a copy, on the zeroed rewards: 6 stage runs, ~1 min.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from cdpc import stage
from cdpc.data import Episode, true_returns, write_dataset
from cdpc.data.store import RESERVED_KEYS, read_episode_fields, user_metadata
from cdpc.study import TaskFiles
from conftest import run_stages

TASK = "reacher-3joints"
# Every stage that learns from D_tar without its rewards, and naive, which learns from two
# of them. Left out for time (each would be one more run): the no_pref decoder (the cdpc
# decoder's notebook and code, one loss weight 0), and evaluate and cat_tr, which measure
# with the env's reward and read D_tar only for held-out preferences.
REWARD_FREE_STAGES = (("models", f"{TASK}/0"), ("decoder", f"{TASK}/0/cdpc"), ("baselines", f"{TASK}/0"),
                      ("dcc", f"{TASK}/0"), ("cmd", f"{TASK}/0"), ("naive_cdpc", f"{TASK}/0"))


def _outputs(project: Path) -> list[Path]:
    """Every output dvc.yaml declares for the reward-free stages, but the executed notebooks
    (papermill records the cells' times in them)."""
    return [path for name, item in REWARD_FREE_STAGES
            for path in stage.stage_outputs(project, stage.dvc_address(name, item)) if path.suffix != ".ipynb"]


def _contents(project: Path) -> dict[str, bytes]:
    """path -> bytes of every file of those outputs (the .sha256 sidecars included)."""
    files = {}
    for output in _outputs(project):
        assert output.exists(), output
        for file in sorted([output] if output.is_file() else output.rglob("*")):
            if file.is_file():
                files[file.relative_to(project).as_posix()] = file.read_bytes()
    return files


def _zero_stored_rewards(path: Path) -> None:
    """Rewrite the dataset at `path` as it was, every stored reward 0 (the learners' view unchanged)."""
    fields = ("observations", "actions", "rewards", "terminations", "truncations", "behaviour", "seed")
    record, arrays = read_episode_fields(path, fields)
    episodes = [Episode(observations=obs, actions=actions, rewards=np.zeros_like(rewards), terminations=terminations,
                        truncations=truncations, behaviour=str(behaviour), seed=int(seed))
                for obs, actions, rewards, terminations, truncations, behaviour, seed in zip(*arrays.values())]
    metadata = {key: value for key, value in user_metadata(record).items() if key not in RESERVED_KEYS}
    write_dataset(path, episodes, env_id=record["env_id"], metadata=metadata)


def test_zeroed_rewards_change_no_output_of_a_reward_free_stage(smoke_pipeline, tmp_path):
    real = _contents(smoke_pipeline.root)
    project = smoke_pipeline.copy(tmp_path / "project")

    dataset = TaskFiles(project, TASK).target_dataset
    assert true_returns(dataset).any()
    _zero_stored_rewards(dataset)  # after data_target made the labels (the task's copy the learners read)
    assert not true_returns(dataset).any()
    for path in _outputs(project):  # from scratch: the resumable stages would resume otherwise
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    run_stages(project, REWARD_FREE_STAGES)
    zeroed = _contents(project)

    assert sorted(zeroed) == sorted(real)
    changed = [path for path in real if real[path] != zeroed[path]]
    assert not changed, f"zeroing D_tar's stored rewards changed the outputs of reward-free stages: {changed}"
