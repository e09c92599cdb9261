"""Benchmark the MuJoCo domains: env steps/s against the stock env, and batched `simulate`.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_envs_mujoco.py [--steps 20000] [--batch 3200]

1. steps/s of every env made with gym.make (same wrappers for all), timing env.step only
   (resets excluded, so episode lengths do not matter) in CPU time of the stepping thread
   (so that other processes on the machine do not count), best of --repeats runs, the runs
   of an env and of its stock env interleaved. Each env is
   compared with the stock v5 env it derives from. "same model" rows measure the overhead of
   this project's env code alone; "edited model" rows also pay for the extra bodies.
2. `simulate` (mujoco.rollout, all cores) at B = --batch against a Python loop of
   set_state + env.step over the same states and actions, in wall time (simulate's work
   runs in other threads), best of --repeats. On a loaded machine this ratio shrinks.

Prints markdown tables (pasted into docs/envs-mujoco.md).
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import cdpc.envs.mujoco_pairs  # noqa: F401  registers the cdpc/ ids
from cdpc.envs.simulate import BatchSimulator, set_state, simulator

# (env id, stock id it derives from, what differs)
STEP_ROWS = [
    ("cdpc/Reacher-obsreward-v0", "Reacher-v5", "same model"),
    ("cdpc/Reacher-3joints-v0", "Reacher-v5", "edited model"),
    ("cdpc/Reacher-4joints-v0", "Reacher-v5", "edited model"),
    ("cdpc/Reacher-5joints-v0", "Reacher-v5", "edited model"),
    ("cdpc/Reacher-6joints-v0", "Reacher-v5", "edited model"),
    ("cdpc/HalfCheetah-obsreward-v0", "HalfCheetah-v5", "same model"),
    ("cdpc/HalfCheetah-stand-v0", "HalfCheetah-v5", "same model"),
    ("cdpc/HalfCheetah-3legs-v0", "HalfCheetah-v5", "edited model"),
    ("cdpc/Walker2d-obsreward-v0", "Walker2d-v5", "same model"),
    ("cdpc/Walker2d-head-v0", "Walker2d-v5", "edited model"),
]
SIMULATE_IDS = ["cdpc/Reacher-obsreward-v0", "cdpc/HalfCheetah-obsreward-v0", "cdpc/Walker2d-obsreward-v0"]


class StepTimer:
    """Times env.step of one env over a fixed action sequence, in this thread's CPU time.

    CPU time (not wall time) so that other processes sharing the cores do not count; each
    call to `run` is one timing run, and the best run counts.
    """

    def __init__(self, env_id: str, steps: int, seed: int = 0):
        self.env = gym.make(env_id)
        self.env.action_space.seed(seed)
        self.actions = [self.env.action_space.sample() for _ in range(steps)]
        self.seed = seed
        self.best = 0.0

    def run(self) -> None:
        env = self.env
        env.reset(seed=self.seed)
        elapsed = 0.0
        for action in self.actions:
            start = time.thread_time()
            _, _, terminated, truncated, _ = env.step(action)
            elapsed += time.thread_time() - start
            if terminated or truncated:
                env.reset()
        self.best = max(self.best, len(self.actions) / elapsed)


def compare_steps(env_id: str, stock_id: str, steps: int, repeats: int) -> tuple[float, float]:
    """(steps/s of env_id, of stock_id), timing runs interleaved so drifts hit both alike."""
    target, stock = StepTimer(env_id, steps), StepTimer(stock_id, steps)
    for _ in range(repeats):
        stock.run()
        target.run()
    target.env.close()
    stock.env.close()
    return target.best, stock.best


def sample_states(env_id: str, batch: int, seed: int = 0):
    """`batch` (state, action) pairs visited by random actions."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    states, actions = [], []
    while len(states) < batch:
        action = env.action_space.sample()
        states.append(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    return env, np.array(states), np.array(actions, dtype=np.float64)


def time_simulate(env_id: str, batch: int, repeats: int) -> tuple[float, float, float, int]:
    """Seconds of one simulate call (all cores, one thread), of the set_state + step loop; threads."""
    env, states, actions = sample_states(env_id, batch)
    batched, single = simulator(env), BatchSimulator(env, nthread=1)
    batched(states, actions)  # warm up the thread pool
    best_batched = min(_timed(lambda: batched(states, actions)) for _ in range(repeats))
    best_single = min(_timed(lambda: single(states, actions)) for _ in range(max(1, repeats // 2)))

    def loop():
        for state, action in zip(states, actions):
            set_state(env, state)
            env.step(action)

    best_loop = min(_timed(loop) for _ in range(max(1, repeats // 2)))
    env.close()
    return best_batched, best_single, best_loop, batched.nthread


def _timed(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5_000, help="env steps a timing run")
    parser.add_argument("--repeats", type=int, default=5, help="timing runs; the best counts")
    parser.add_argument("--batch", type=int, default=3200, help="B for simulate")
    args = parser.parse_args()

    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"CPU cores available: {len(os.sched_getaffinity(0))}; load average {load}; "
          f"steps a run: {args.steps}; best of {args.repeats}\n")
    print("| env | derives from | differs by | steps/s | stock steps/s | change |")
    print("|---|---|---|---:|---:|---:|")
    for env_id, stock_id, kind in STEP_ROWS:
        speed, stock_speed = compare_steps(env_id, stock_id, args.steps, args.repeats)
        change = 100.0 * (speed / stock_speed - 1.0)
        print(f"| {env_id} | {stock_id} | {kind} | {speed:,.0f} | {stock_speed:,.0f} | {change:+.1f}% |",
              flush=True)

    print(f"\n| source env (B={args.batch}) | simulate | simulate, 1 thread | set_state + step loop "
          "| speed-up | speed-up, 1 thread | threads |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for env_id in SIMULATE_IDS:
        batched, single, loop, threads = time_simulate(env_id, args.batch, args.repeats)
        print(f"| {env_id} | {1e3 * batched:.1f} ms | {1e3 * single:.1f} ms | {1e3 * loop:.1f} ms "
              f"| {loop / batched:.1f}x | {loop / single:.1f}x | {threads} |", flush=True)


if __name__ == "__main__":
    main()
