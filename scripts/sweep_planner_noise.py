"""Choose the planners' exploration noise on VALIDATION episodes (never the evaluation's).

    MUJOCO_GL=egl .venv/bin/python scripts/sweep_planner_noise.py [--task reacher-3joints] [--seed 0]

Runs the cross-domain MPC agent with the trained CDPC decoder and the learned models of one
seed (the outputs of stages models@ and decoder@) for a few values of each planner's noise:
random shooting's std on the BC actions (the authors' 0.01 on the first action only, or on
every action), and CEM's / MPPI's sampling std. Each setting runs `--episodes` validation
episodes (reset seeds cdpc.evaluate.VALIDATION_SEED + i). Prints a markdown table of mean
true target return ± std; the defaults in params.yaml `mpc` were chosen from it (README).
"""

from __future__ import annotations

import argparse

import numpy as np

from cdpc import evaluate
from cdpc.envs import make_env, pair
from cdpc.models import BCPolicy, EnsembleDynamics, StateDecoder
from cdpc.mpc import CrossDomainMPC, make_planner
from cdpc.paths import project_root
from cdpc.study import TaskFiles
from cdpc.threads import torch_threads

SETTINGS = [("random_shooting", 0.01, "first"), ("random_shooting", 0.05, "all"), ("random_shooting", 0.1, "all"),
            ("random_shooting", 0.3, "all"), ("cem", 0.05, "all"), ("cem", 0.1, "all"), ("cem", 0.3, "all"),
            ("mppi", 0.05, "all"), ("mppi", 0.1, "all"), ("mppi", 0.3, "all")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="reacher-3joints")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=10)
    args = parser.parse_args()

    files, domains = TaskFiles(project_root(), args.task), pair(args.task)
    dynamics = EnsembleDynamics.load(files.models(args.seed) / "dynamics.pt")
    bc = BCPolicy.load(files.models(args.seed) / "bc.pt")
    decoder = StateDecoder.load(files.decoder(args.seed, "cdpc") / "decoder.pt")
    env = make_env(domains.target_id)
    low, high = env.action_space.low, env.action_space.high
    env.close()

    print(f"{args.task}, seed {args.seed}: {args.episodes} validation episodes, h = 20, m = 50, 3 iterations\n")
    print("| planner | noise std | on | validation return |")
    print("|---|---|---|---|")
    with torch_threads(1):
        for planner_name, std, on in SETTINGS:
            planner = make_planner(planner_name, horizon=20, samples=50, action_low=low, action_high=high,
                                   seed=args.seed, iterations=3, elites=5, init_std=std)
            agent = CrossDomainMPC(planner, bc, dynamics, decoder, domains.source_reward, domains.source_act_dim,
                                   noise_std=std, noise_on=on)
            returns = evaluate.episode_returns(agent, domains.target_id, args.episodes, validation=True)
            print(f"| {planner_name} | {std} | {on if planner_name == 'random_shooting' else 'all'} | "
                  f"{returns.mean():.2f} ± {returns.std():.2f} |", flush=True)
    print(f"\nBC alone: {np.mean(evaluate.episode_returns(bc.act, domains.target_id, args.episodes, validation=True)):.2f}")


if __name__ == "__main__":
    main()
