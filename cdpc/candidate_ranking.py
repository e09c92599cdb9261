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
Only a target env that can be set to an observation can be measured (`measurable`: the MuJoCo
families; Walker2d's observation clips velocities to ±10, so a window starts from the clipped
state).
"""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import torch
from scipy import stats
from tqdm.auto import tqdm

from cdpc.baselines import cat_tr
from cdpc.decoder_training import checkpoint_path
from cdpc.envs import make_env
from cdpc.envs.simulate import layout_of, set_state
from cdpc.evaluate import VALIDATION_SEED
from cdpc.models import MLPMap, StateDecoder
from cdpc.mpc import CrossDomainMPC, RandomShooting
from cdpc.returns import decoded_source_return
from cdpc.study import TaskFiles

STATE_COLUMNS = ("episode", "step", "imagined", "real", "pick_gain", "best_gain")
STATES_PER_EPISODE = 50  # measured states an episode at most: each costs m x h env steps


def study_decoders(files: TaskFiles, seed: int) -> dict[str, object]:
    """Every trained decoder of one learning run, under its method's name: CDPC's (trained,
    without L_pref, untrained) and the final state maps of DCC, CMD and CAT-TR, the files their
    stages evaluated."""
    run = files.run(seed)
    return {"cdpc": StateDecoder.load(files.decoder(seed, "cdpc") / "decoder.pt"),
            "cdpc_no_pref": StateDecoder.load(files.decoder(seed, "no_pref") / "decoder.pt"),
            "untrained_decoder": StateDecoder.load(checkpoint_path(files.decoder(seed, "cdpc"), 0)),
            "dcc": MLPMap.load(run / "dcc" / "state_map.pt"),
            "cmd": MLPMap.load(run / "cmd" / "state_map.pt"),
            "cat_tr": MLPMap.load(run / "cat_tr" / cat_tr.ENCODER_FILE)}


def measurable(target_id: str) -> bool:
    """Whether the target env can be set to an observation (`cdpc.envs.simulate.set_state`):
    the MuJoCo families; robosuite's state is more than its observation."""
    env = make_env(target_id)
    try:
        layout_of(env)
        return True
    except (ValueError, AttributeError):  # not a MuJoCo env of a known family (robosuite has no .model)
        return False
    finally:
        env.close()


def window_outcomes(env, start: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(true returns [m], real states [m, h+1, d], mask [m, h]) of each action sequence [m, h, a]
    run from `start`; a terminal state ends its window (mask 0 after it, the state repeated)."""
    base = env.unwrapped  # no time limit: a window may run past the episode's end
    m, h = actions.shape[:2]
    returns, states, mask = np.zeros(m), np.zeros((m, h + 1, len(start))), np.zeros((m, h))
    for i in range(m):
        states[i, 0] = set_state(base, start)
        for t in range(h):
            states[i, t + 1], reward, terminated, _, _ = base.step(actions[i, t])
            returns[i] += reward
            mask[i, t] = 1.0
            if terminated:
                states[i, t + 2:] = states[i, t + 1]
                break
    return returns, states, mask


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation, NaN where either side is constant (nothing to rank)."""
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(stats.spearmanr(x, y).statistic)


@torch.no_grad()
def decoded_returns(decoder, states: np.ndarray, mask: np.ndarray, source_reward, source_action_dim: int) -> np.ndarray:
    """The undiscounted decoded source return [m] of target trajectories [m, h+1, d] (mask [m, h])."""
    source = decoder.eval()(torch.as_tensor(states, dtype=torch.float32))
    return decoded_source_return(source, source_reward, source_action_dim, 1.0,
                                 mask=torch.as_tensor(mask, dtype=torch.float32)).numpy()


def visited_states_ranking(agent: CrossDomainMPC, decoder, target_id: str, episodes: int, source_reward,
                           source_action_dim: int, max_episode_steps: int = 0, label: str = "") -> pd.DataFrame:
    """One row per measured state of the agent's validation episodes (STATE_COLUMNS).

    At most STATES_PER_EPISODE states of an episode are measured, evenly spaced (all of a
    50-step Reacher episode; every 20th of a 1000-step HalfCheetah one). The agent must plan
    by random shooting: its candidates are then the paper's, BC through the model with noise,
    and each step keeps them (`RandomShooting.last_candidates`).
    """
    if not isinstance(agent.planner, RandomShooting):
        raise ValueError(f"the agent must plan by random shooting, got {type(agent.planner).__name__}")
    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    env, probe = make_env(target_id, **kwargs), make_env(target_id)
    stride = -(-(max_episode_steps or env.spec.max_episode_steps) // STATES_PER_EPISODE)
    probe.reset(seed=0)
    rows = []
    for episode in tqdm(range(episodes), desc=label or "candidate ranking", unit="episode"):
        observation, _ = env.reset(seed=VALIDATION_SEED + episode)
        agent.reset(VALIDATION_SEED + episode)
        for step in itertools.count():
            action = agent(observation)
            if step % stride == 0:
                actions = agent.planner.last_candidates.cpu().numpy()
                scores = agent.planner.last_scores.cpu().numpy()
                true, real, mask = window_outcomes(probe, observation, actions)
                decoded = decoded_returns(decoder, real, mask, source_reward, source_action_dim)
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
