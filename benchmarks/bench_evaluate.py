"""Benchmark lockstep evaluation against one episode at a time, with the trained models (issue 17).

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_evaluate.py [--task reacher-3joints] [--seed 0]
                                                                [--threads 1 2] [--validation]

Runs the cross-domain planner with CDPC's trained decoder (stages models and decoder of TASK and
SEED must have run) on the evaluation episodes of params `evaluation`, for each planner of
`evaluation.planners`, twice: one episode after another (`cdpc.rollouts.sequential_returns`,
the agent reset with each episode's seed) and every episode in lockstep
(`cdpc.rollouts.episode_returns`). Each episode's planner draws from its own seeded stream, so
both runs plan the same episodes; they may differ only where batched products sum in another
order. Prints, per planner and thread count: wall times, the speed-up, the share of control
steps whose actions are bit-identical, the largest action difference and the largest return
difference. The evaluate stage's own end-to-end time is measured by running the stage.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import yaml

from cdpc import evaluate, rollouts
from cdpc.envs import make_env
from cdpc.models import StateDecoder
from cdpc.paths import project_root
from cdpc.protocol import Protocol
from cdpc.threads import torch_threads


class Recorded(rollouts.LockstepPolicy):
    """The agent, with every action it takes kept per episode (in the order of `reset`'s seeds)."""

    def __init__(self, agent):
        self.agent, self.actions = agent, {}

    def reset(self, seeds):
        self.seeds = rollouts.as_seeds(seeds)
        self.actions.update({seed: [] for seed in self.seeds})
        self.agent.reset(self.seeds)

    def act(self, observations, episodes):
        actions = self.agent.act(observations, episodes)
        for e, action in zip(episodes, actions):
            self.actions[self.seeds[e]].append(action)
        return actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="reacher-3joints")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--validation", action="store_true", help="the validation episodes instead")
    args = parser.parse_args()
    params = yaml.safe_load((project_root() / "params.yaml").read_text())
    protocol = Protocol.from_parameters(args.task, args.seed, mpc=params["mpc"], evaluation=params["evaluation"],
                                        gamma=params["decoder"]["gamma"],
                                        max_episode_steps=params["data"]["max_episode_steps"])
    decoder = StateDecoder.load(protocol.files.decoder(args.seed, "cdpc") / "decoder.pt")
    count = protocol.evaluation.validation_episodes if args.validation else protocol.evaluation.episodes
    base = evaluate.VALIDATION_SEED if args.validation else evaluate.EVALUATION_SEED
    seeds = list(range(base, base + count))
    kwargs = {"max_episode_steps": protocol.max_episode_steps} if protocol.max_episode_steps else {}
    print(f"{args.task}, seed {args.seed}: {count} {'validation' if args.validation else 'evaluation'} episodes, "
          f"m = {protocol.planner_settings.samples}, h = {protocol.planner_settings.horizon}\n")
    print("| planner | threads | one at a time (s) | lockstep (s) | speed-up | identical actions | "
          "largest action difference | largest return difference |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for planner in protocol.evaluation.planners:
        for threads in args.threads:
            with torch_threads(threads), torch.inference_mode():
                alone = Recorded(protocol.agent(decoder, planner))
                env = make_env(protocol.domains.target_id, **kwargs)
                start = time.perf_counter()
                one_by_one = rollouts.sequential_returns(alone, env, seeds)
                sequential_s = time.perf_counter() - start
                env.close()
                together = Recorded(protocol.agent(decoder, planner))
                start = time.perf_counter()
                lockstep = rollouts.episode_returns(together, lambda: make_env(protocol.domains.target_id, **kwargs),
                                                    seeds)
                lockstep_s = time.perf_counter() - start
            steps = [(a, b) for seed in seeds for a, b in zip(alone.actions[seed], together.actions[seed])]
            identical = np.mean([np.array_equal(a, b) for a, b in steps])
            largest = max(float(np.abs(a - b).max()) for a, b in steps)
            print(f"| {planner} | {threads} | {sequential_s:.1f} | {lockstep_s:.1f} | {sequential_s / lockstep_s:.2f}x "
                  f"| {100 * identical:.1f}% | {largest:.1e} | {np.abs(one_by_one - lockstep).max():.1e} |", flush=True)


if __name__ == "__main__":
    main()
