"""The measurement protocol every method of one task and seed shares (evaluation and baselines).

Every method is measured the same way, so the stages of CDPC and of its baselines can share
every figure:

- its **true target return** on the evaluation episodes (`returns`: the initial states of
  `cdpc.evaluate`, the same for every method and seed);
- for a method with a target→source state decoder (CDPC's LSTM, or a baseline's per-step
  state map), the **cross-domain planner with that decoder** (`agent`: the same BC
  proposal and target dynamics of stage `models`, the planner of params `mpc`), and the
  decoder's **held-out preference accuracy** (`accuracy`, App. C.3);
- the **decoder curve** of Fig. 6 (`decoder_curve`): the planner with each checkpoint, on
  the *validation* episodes, with its preference accuracy.

`Protocol` loads what that needs once (models, D_tar's episodes without rewards, the held-out
labels); nothing here learns.
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np
import pandas as pd

from cdpc import config, data as datasets, evaluate
from cdpc.envs import make_env, pair
from cdpc.models import BCPolicy, EnsembleDynamics
from cdpc.mpc import CrossDomainMPC, cross_domain_agent
from cdpc.paths import project_root
from cdpc.study import TaskFiles


class Protocol:
    """Returns, planner agents, preference accuracy and decoder curves for `task` and `seed`.

    planner: the params `mpc` section (config.MPCParams); evaluation: params `evaluation`
    (config.EvaluationParams); gamma: the discount of the decoded source return in the
    preference accuracy (params decoder.gamma).
    """

    def __init__(self, files: TaskFiles, seed: int, *, planner, evaluation, gamma: float, max_episode_steps: int = 0):
        self.files, self.seed, self.gamma = files, int(seed), float(gamma)
        self.planner_settings, self.evaluation, self.max_episode_steps = planner, evaluation, int(max_episode_steps)
        self.domains = pair(files.task)
        env = make_env(self.domains.target_id)
        self.action_low, self.action_high = env.action_space.low, env.action_space.high
        env.close()
        self.bc = BCPolicy.load(files.models(seed) / "bc.pt")
        self.dynamics = EnsembleDynamics.load(files.models(seed) / "dynamics.pt")
        # the learner's view of D_tar (no rewards) and the held-out labels, for the accuracy
        self.episodes = datasets.PaddedEpisodes(datasets.load_learner_dataset(files.target_dataset))
        self.heldout = datasets.PreferenceLabels.load(files.preferences).heldout_pairs()

    @classmethod
    def from_parameters(cls, task: str, seed: int, *, mpc, evaluation, gamma: float,
                        max_episode_steps: int = 0, condition: str = "") -> "Protocol":
        """The protocol of a notebook's parameters cell, every value checked before anything loads.

        mpc, evaluation: the sections as the cell writes them (dicts, checked whole), or already
        checked (a sweep's planner condition, a part of `evaluation`). A bad value raises
        config.ParamsError naming its key. condition: a data sweep's (cdpc.study.TaskFiles).
        """
        planner = config.validate_section("mpc", mpc) if isinstance(mpc, dict) else mpc
        evaluation = config.validate_section("evaluation", evaluation) if isinstance(evaluation, dict) else evaluation
        config.validate_parts(decoder={"gamma": gamma}, data={"max_episode_steps": max_episode_steps})
        config.validate_run(task, seed)
        return cls(TaskFiles(project_root(), task, condition), seed, planner=planner, evaluation=evaluation, gamma=gamma,
                   max_episode_steps=max_episode_steps)

    def agent(self, decoder, planner: str = "random_shooting") -> CrossDomainMPC:
        """The cross-domain planner with `decoder` (any target→source state decoder)."""
        return cross_domain_agent(decoder, bc=self.bc, dynamics=self.dynamics, domains=self.domains,
                                  settings=self.planner_settings, action_low=self.action_low,
                                  action_high=self.action_high, seed=self.seed, planner=planner)

    def returns(self, policy: Callable, label: str, validation: bool = False) -> np.ndarray:
        """True target returns of `policy` on the evaluation (or validation) episodes."""
        n = self.evaluation.validation_episodes if validation else self.evaluation.episodes
        return evaluate.episode_returns(policy, self.domains.target_id, n, validation=validation,
                                        max_episode_steps=self.max_episode_steps, label=label)

    def accuracy(self, decoder) -> float:
        """Held-out preference accuracy of `decoder` (App. C.3)."""
        return evaluate.preference_accuracy(decoder, self.episodes, self.heldout, self.domains.source_reward,
                                            self.domains.source_act_dim, self.gamma)

    def decoder_curve(self, method: str, checkpoints: Iterable[tuple[int, object]]) -> pd.DataFrame:
        """Fig. 6: the planner's validation return and the accuracy of each (iteration, decoder)."""
        return evaluate.checkpoint_curve(
            method, checkpoints,
            lambda decoder: self.returns(self.agent(decoder), f"{method} checkpoint", validation=True).mean(),
            self.accuracy)
