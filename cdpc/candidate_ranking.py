"""The decoder on what the planner asks: ranking the candidates that start from one state.

L_pref trains the decoder to rank whole D_tar trajectories, and preference accuracy measures
that. The planner asks something else at every step: among the m candidates it imagined from
the current state, which does best over the next h steps? This module measures how well each
decoder answers, at the states the agent with that decoder visits on the validation episodes:

- the planner's own m candidates at each visited state: their actions and their scores, the
  decoded source return of the imagined trajectories (what the planner ranks by);
- each candidate's actions executed in the real target env from that state (`set_state`),
  open loop: its true return over the h steps, and its real states. This reads the true
  target reward, so it is on the privileged side of the reward firewall, like
  `cdpc.evaluate`: it measures, and nothing it computes reaches a learner;
- within each state, three numbers:
  - `imagined`: Spearman's rank correlation of the planner's scores with the true returns (the
    question the planner asks, through the model);
  - `real`: the same for the decoded return of the *real* states of the candidates (the
    decoder alone, without the model's errors);
  - `pick_gain`: the true return of the best-scored candidate minus the candidates' mean, beside
    `best_gain` (the best candidate's): what the pick is worth over a random candidate.

Returns are undiscounted over the h steps, as the planner scores (`cdpc.mpc.CrossDomainMPC`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch
from scipy import stats
from tqdm.auto import tqdm

from cdpc.baselines import cat_tr, correspondence
from cdpc.decoder_training import checkpoint_path
from cdpc.envs import make_env
from cdpc.envs.simulate import set_state
from cdpc.evaluate import VALIDATION_SEED
from cdpc.models import MLPMap, StateDecoder
from cdpc.mpc import CrossDomainMPC, RandomShooting
from cdpc.returns import decoded_source_return

STATE_COLUMNS = ("episode", "step", "imagined", "real", "pick_gain", "best_gain")


def study_decoders(run: Path) -> dict[str, object]:
    """Every trained decoder of one learning run (`TaskFiles.run(seed)`), under its method's name.

    CDPC's (trained, without L_pref, untrained) and the final state maps of DCC, CMD and CAT-TR,
    each the last checkpoint its stage wrote (the map its stage evaluated).
    """
    decoders = {"cdpc": StateDecoder.load(run / "decoder_cdpc" / "decoder.pt"),
                "cdpc_no_pref": StateDecoder.load(run / "decoder_no_pref" / "decoder.pt"),
                "untrained_decoder": StateDecoder.load(checkpoint_path(run / "decoder_cdpc", 0))}
    for method in ("dcc", "cmd"):
        last = correspondence.checkpoint_iterations(run / method)[-1]
        decoders[method] = MLPMap.load(correspondence.checkpoint_path(run / method, last))
    decoders["cat_tr"] = MLPMap.load(cat_tr.checkpoint_path(run / "cat_tr", cat_tr.checkpoint_iterations(run / "cat_tr")[-1]))
    return decoders


def window_outcomes(env, start: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(true returns [m], real states [m, h+1, d]) of each action sequence [m, h, a] run from `start`."""
    base = env.unwrapped  # no time limit: a window may run past the episode's end
    m, h = actions.shape[:2]
    returns, states = np.zeros(m), np.zeros((m, h + 1, len(start)))
    for i in range(m):
        states[i, 0] = set_state(base, start)
        for t in range(h):
            states[i, t + 1], reward, terminated, _, _ = base.step(actions[i, t])
            returns[i] += reward
            if terminated:  # a terminal state ends the window (Reacher has none)
                states[i, t + 2:] = states[i, t + 1]
                break
    return returns, states


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation, NaN where either side is constant (nothing to rank)."""
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(stats.spearmanr(x, y).statistic)


@torch.no_grad()
def decoded_returns(decoder, states: np.ndarray, source_reward, source_action_dim: int) -> np.ndarray:
    """The undiscounted decoded source return [m] of target trajectories [m, h+1, d]."""
    source = decoder.eval()(torch.as_tensor(states, dtype=torch.float32))
    return decoded_source_return(source, source_reward, source_action_dim, 1.0).numpy()


def visited_states_ranking(agent: CrossDomainMPC, decoder, target_id: str, episodes: int, source_reward,
                           source_action_dim: int, max_episode_steps: int = 0, label: str = "") -> pd.DataFrame:
    """One row per state the agent visits on the validation episodes (STATE_COLUMNS).

    The agent must plan by random shooting: its candidates are then the paper's, BC through the
    model with noise, and each step keeps them (`RandomShooting.last_candidates`).
    """
    if not isinstance(agent.planner, RandomShooting):
        raise ValueError(f"the agent must plan by random shooting, got {type(agent.planner).__name__}")
    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    env, probe = make_env(target_id, **kwargs), make_env(target_id)
    probe.reset(seed=0)
    rows = []
    for episode in tqdm(range(episodes), desc=label or "candidate ranking", unit="episode"):
        observation, _ = env.reset(seed=VALIDATION_SEED + episode)
        agent.reset(VALIDATION_SEED + episode)
        for step in range(10**9):
            action = agent(observation)
            actions = agent.planner.last_candidates.cpu().numpy()
            scores = agent.planner.last_scores.cpu().numpy()
            true, real = window_outcomes(probe, observation, actions)
            decoded = decoded_returns(decoder, real, source_reward, source_action_dim)
            rows.append((episode, step, spearman(scores, true), spearman(decoded, true),
                         true[scores.argmax()] - true.mean(), true.max() - true.mean()))
            observation, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    env.close()
    probe.close()
    return pd.DataFrame(rows, columns=list(STATE_COLUMNS))


def summarise(states: pd.DataFrame) -> dict[str, float]:
    """A decoder's means over the visited states, and the share of the best gain its picks get."""
    summary = {name: float(states[name].mean()) for name in ("imagined", "real", "pick_gain", "best_gain")}
    summary["gain_share"] = summary["pick_gain"] / summary["best_gain"] if summary["best_gain"] > 0 else float("nan")
    summary["states"] = int(len(states))
    return summary
