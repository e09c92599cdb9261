"""Benchmark one decoder training iteration (Eq. 5) on CPU, with both forms of L_dcc (issue 5).

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_decoder.py [--iterations 30] [--threads 1 2]

An iteration = what `cdpc.decoder_training.train_decoder` does per Adam step at the authors'
sizes on Reacher -> Reacher-3joints: 32 labelled pairs of 50-step target trajectories decoded
by the LSTM decoder (hidden 128), L_pref on their source returns, L_dcc on all 3,200 decoded
transitions with pi_src's actions (an SB3 SAC actor, 256x256) through either the true source
simulator (mujoco.rollout) or a learned source model (5 members of 3 x 200, frozen), L_rec
through the encoder, one backward pass and one Adam step on decoder and encoder; the rest of
the settings are params.yaml's decoder section. Data and weights are random: only the time
matters. Mean wall time of --iterations steps after 3 warm-up steps. The authors' code: 0.94 s an iteration on this machine (DESIGN.md).
Prints a markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import SAC

from cdpc import config
from cdpc.data import TargetDataset, make_preferences
from cdpc.decoder_training import source_side, train_decoder
from cdpc.envs import make_env, pair
from cdpc.models import EnsembleDynamics

EPISODES, STEPS = 400, 50
PARAMS = config.load(Path(__file__).resolve().parents[1] / "params.yaml")


def reacher_data(rng: np.random.Generator) -> tuple[TargetDataset, object]:
    target = make_env("cdpc/Reacher-3joints-v0")
    observations, actions = [], []
    for episode in range(EPISODES):  # real target states: random actions from fresh initial states
        obs, _ = target.reset(seed=episode)
        observations.append(obs)
        for _ in range(STEPS):
            action = rng.uniform(-1, 1, 3).astype(np.float32)
            obs, *_ = target.step(action)
            observations.append(obs)
            actions.append(action)
    n = EPISODES * STEPS
    dataset = TargetDataset(env_id="cdpc/Reacher-3joints-v0", observations=np.array(observations, np.float32),
                            actions=np.array(actions), terminations=np.zeros(n, bool), truncations=np.zeros(n, bool),
                            episode_lengths=np.full(EPISODES, STEPS))
    labels = make_preferences(rng.standard_normal(EPISODES), dataclasses.replace(
        PARAMS.preferences, n_pairs=2000, n_heldout_pairs=0, heldout_fraction=0.0, seed=0))
    return dataset, labels


def seconds_per_iteration(dataset, labels, side, dcc_form: str, iterations: int) -> float:
    warmup = 3
    settings = dataclasses.replace(PARAMS.decoder, iterations=warmup, checkpoint_every=10_000, dcc_form=dcc_form)
    with tempfile.TemporaryDirectory() as tmp:
        train_decoder(dataset, labels, side, settings, tmp, seed=0, progress=False)
    settings = dataclasses.replace(settings, iterations=iterations)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        train_decoder(dataset, labels, side, settings, tmp, seed=0, progress=False)
        return (time.perf_counter() - start) / iterations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    dataset, labels = reacher_data(rng)
    domains = pair("reacher-3joints")
    expert = SAC("MlpPolicy", make_env(domains.source_id), policy_kwargs={"net_arch": [256, 256]}, device="cpu", seed=0)
    source_model = EnsembleDynamics(domains.source_obs_dim, domains.source_act_dim, members=5, hidden=200, layers=3)
    source_states = rng.standard_normal((1000, domains.source_obs_dim))

    print(f"decoder training iteration: 32 pairs x {STEPS} steps, L_dcc on 3,200 transitions; "
          f"mean of {args.iterations} iterations (s)\n")
    print("| L_dcc form | " + " | ".join(f"{t} thread{'s' * (t > 1)}" for t in args.threads) + " |")
    print("|---|" + "---|" * len(args.threads))
    for dcc_form in ("simulator", "model"):
        side = source_side(domains, expert, source_states, dcc_form, source_model)
        cells = []
        for threads in args.threads:
            torch.set_num_threads(threads)
            cells.append(f"{seconds_per_iteration(dataset, labels, side, dcc_form, args.iterations):.3f}")
        print(f"| {dcc_form} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
