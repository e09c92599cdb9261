"""Steps per second of the robosuite envs: our gym env vs the raw robosuite env.

For every env of the robosuite pairs this times (a) the raw robosuite env built with the
same robot, task and controller (`make_raw_env`) and (b) our `RobosuiteEnv` through
`gym.make` (flattening, reward-state entries, gymnasium's checker wrappers). The ratio is the
wrapper overhead (goal <= 10%). It also prints each target's steps/s against its source's,
the robot-vs-robot (or task-vs-task) cost.

Both are stepped with the same uniform random actions, resetting at the horizon (500) outside
the timed region, one process, one thread. Usage:

    MUJOCO_GL=egl python benchmarks/bench_envs_robosuite.py [--steps 1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from cdpc.envs.pairs import ROBOSUITE_PAIR_NAMES
from cdpc.envs.robosuite_envs import make_raw_env
from cdpc.envs.robosuite_pairs import PAIR_DOMAINS, env_id, make


def _steps_per_second(reset, step, action_dim, steps, repeats, seed=0):
    """Best of `repeats` timings of `steps` random steps (reset at the horizon, not timed)."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, action_dim)).astype(np.float32)
    best = 0.0
    for _ in range(repeats):
        reset()
        elapsed = 0.0
        for action in actions:
            start = time.perf_counter()
            done = step(action)
            elapsed += time.perf_counter() - start
            if done:
                reset()
        best = max(best, steps / elapsed)
    return best


def bench_domain(task, robot, steps, repeats):
    """(raw steps/s, gym steps/s, median overhead %, flatten µs a step) for one env.

    Raw and gym blocks alternate so machine load drifts hit both alike; the overhead is the
    median over blocks of raw/gym - 1. The flatten cost (building our observation from
    robosuite's dict, reward-state entries included) is timed alone as a low-noise check.
    """
    raw = make_raw_env(task, robot)
    env = make(env_id(task, robot))
    env.reset(seed=0)
    raw_step = lambda a: raw.step(a)[2]  # noqa: E731
    gym_step = lambda a: any(env.step(a)[2:4])  # noqa: E731
    raw_runs, gym_runs = [], []
    for r in range(repeats):
        raw_runs.append(_steps_per_second(raw.reset, raw_step, raw.action_dim, steps, 1, seed=r))
        gym_runs.append(_steps_per_second(lambda: env.reset(), gym_step, raw.action_dim, steps, 1, seed=r))
    overhead = float(np.median([100 * (rs / gs - 1) for rs, gs in zip(raw_runs, gym_runs)]))

    unwrapped = env.unwrapped
    obs_dict = unwrapped.raw._get_observations()
    start = time.perf_counter()
    for _ in range(1000):
        unwrapped._flatten(obs_dict)
    flatten_us = (time.perf_counter() - start) * 1e3
    raw.close()
    env.close()
    return max(raw_runs), max(gym_runs), overhead, flatten_us


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    make_raw_env("Lift", "Panda").close()  # pay robosuite's one-off JIT before timing
    results = {}
    for name in ROBOSUITE_PAIR_NAMES:
        for task, robot in PAIR_DOMAINS[name]:
            if (task, robot) not in results:
                results[task, robot] = bench_domain(task, robot, args.steps, args.repeats)

    print(f"steps/s, best of {args.repeats} alternating blocks of {args.steps} random steps, OSC_POSE")
    print("| env id | raw robosuite | gym env | overhead (median of blocks) | flatten µs/step | flatten share |")
    print("|---|---|---|---|---|---|")
    for (task, robot), (raw_sps, gym_sps, overhead, flatten_us) in results.items():
        share = 100 * flatten_us * 1e-6 * raw_sps
        print(
            f"| {env_id(task, robot)} | {raw_sps:.0f} | {gym_sps:.0f} | {overhead:+.1f}% | {flatten_us:.0f} | {share:.2f}% |"
        )
    print()
    print("| pair | source gym env | target gym env | target / source |")
    print("|---|---|---|---|")
    for name in ROBOSUITE_PAIR_NAMES:
        source, target = PAIR_DOMAINS[name]
        s, t = results[source][1], results[target][1]
        print(f"| {name} | {s:.0f} | {t:.0f} | {t / s:.2f} |")


if __name__ == "__main__":
    main()
