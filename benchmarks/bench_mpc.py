"""Benchmark one cross-domain MPC control step of each planner (issue 5's speed target).

    .venv/bin/python benchmarks/bench_mpc.py [--repeats 20] [--threads 1 2] [--samples 50 1000]
                                             [--episodes 20] [--device cpu|cuda]

A control step = everything the agent does between observing s_t and acting, at h = 20 on
Reacher-3joints sizes (target state 13, action 3; source state 10, source action 2): the agent
the pipeline runs, `cdpc.mpc.CrossDomainMPC.plan`, with the planners of `cdpc.mpc.make_planner`
(random shooting: the paper's closed-loop candidates, noise on every action), on the fast path
of `cdpc.imagination.Imagination` (the models' inference forms, one LSTM call):
- the BC policy (MLP 64-128-64-32 GELU, tanh) rolled through the learned dynamics (the nominal
  sequence, or for the paper's planner the m noisy closed-loop candidates);
- the candidates through the dynamics (an ensemble of 5 MLPs, each `--layers` hidden layers of
  `--hidden` (default 5 x 250), ReLU, predicting state deltas; each candidate is propagated by
  one member, members batched in one bmm), decoded by a 1-layer LSTM(128) + MLP 128-64-10, and
  scored by the decoded source return (torch Reacher source reward, zero source actions).
The models are the project's own (cdpc.models) with random weights: only the time matters.
Median wall time of --repeats steps after warm-up. A second table times lockstep evaluation
(issue 17): one control step of --episodes episodes planned together (`plan` on a batch of
states, every episode's candidates in one batch), divided by the episode count: the amortised
cost of one episode's step. Target: <= 2 ms at m = 50 with 20 episodes. `--hidden 200 --layers 3` gives the default
profile's dynamics model.
Targets (issue 5): <= 5 ms at m = 50, <= 20 ms at m = 1000 (the authors' code: 237 ms at m = 50).
A third table times the planners alone on a toy score (-|actions|², no models): the
planners' own overhead, separated from the cost of the models they call.
A last table gives the compute floor: the multiply-adds of one paper-planner control step,
counted from the models' layer shapes, divided by the fp32 matrix-product rate measured on
this machine (a 2048 x 2048 x 2048 product, the rate at which small products can only do
worse). No implementation reaches it; a target below it cannot be met on this machine.
Prints markdown tables.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from cdpc import config, mpc
from cdpc.envs.source_rewards import reacher_reward
from cdpc.models import BCPolicy, EnsembleDynamics, EnsembleLinear, StateDecoder

D_TAR, A_TAR, D_SRC, A_SRC, HORIZON, MEMBERS = 13, 3, 10, 2, 20, 5


def median_ms(run, repeats: int, warmup: int = 3, device: torch.device = torch.device("cpu")) -> float:
    """Median wall time of `run()` in ms over `repeats` calls after `warmup` calls (on CUDA,
    up to the end of the work it queued)."""
    synchronize = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    times = []
    for i in range(repeats + warmup):
        synchronize()
        start = time.perf_counter()
        run()
        synchronize()
        if i >= warmup:
            times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def multiply_adds_per_candidate(policy: BCPolicy, dynamics: EnsembleDynamics, decoder: StateDecoder,
                                horizon: int) -> int:
    """Multiply-adds one candidate costs in a paper-planner step: h BC and dynamics steps
    (one member), h + 1 decoder steps (the LSTM reads the start state too)."""
    bc = sum(m.in_features * m.out_features for m in policy.net if isinstance(m, torch.nn.Linear))
    member = sum(m.weight.shape[1] * m.weight.shape[2] for m in dynamics.net if isinstance(m, EnsembleLinear))
    lstm = decoder.lstm
    cell = 4 * lstm.hidden_size * (lstm.input_size + lstm.hidden_size)
    head = sum(m.in_features * m.out_features for m in decoder.head if isinstance(m, torch.nn.Linear))
    return horizon * (bc + member) + (horizon + 1) * (cell + head)


def matmul_rate(threads: int, device: torch.device, size: int = 2048, repeats: int = 7) -> float:
    """fp32 multiply-adds per second of a size^3 matrix product with `threads` threads."""
    torch.set_num_threads(threads)
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    return size ** 3 / (median_ms(lambda: a @ b, repeats, warmup=3, device=device) / 1e3)


def settings(samples: int, iterations: int) -> config.MPCParams:
    """The params `mpc` section of a benchmark row: noise on every action, CEM elites m/10."""
    return config.MPCParams(horizon=HORIZON, samples=samples, noise_std=0.1, noise_on="all", iterations=iterations,
                            elites=max(1, samples // 10), init_std=0.3, temperature=1.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--samples", type=int, nargs="+", default=[50, 1000])
    parser.add_argument("--episodes", type=int, nargs="+", default=[20], help="episodes in lockstep")
    parser.add_argument("--iterations", type=int, default=3, help="CEM/MPPI iterations (m samples each)")
    parser.add_argument("--layers", type=int, default=5, help="hidden layers per dynamics member")
    parser.add_argument("--hidden", type=int, default=250, help="width of the dynamics members' layers")
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    args = parser.parse_args()
    if args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: no CUDA device is visible to torch here")
    device = torch.device(args.device)

    torch.manual_seed(0)
    dynamics = EnsembleDynamics(D_TAR, A_TAR, members=MEMBERS, hidden=args.hidden, layers=args.layers).to(device).eval()
    decoder, policy = StateDecoder(D_TAR, D_SRC).to(device).eval(), BCPolicy(D_TAR, A_TAR).to(device).eval()
    state = torch.randn(D_TAR, device=device)
    low, high = -torch.ones(A_TAR), torch.ones(A_TAR)

    def table(title: str, cell) -> None:
        print(f"{title}\n")
        print("| planner | m | " + " | ".join(f"{t} thread{'s' * (t > 1)}" for t in args.threads) + " |")
        print("|---|---|" + "---|" * len(args.threads))
        for planner_name in mpc.PLANNERS:
            for samples in args.samples:
                cells = []
                for threads in args.threads:
                    torch.set_num_threads(threads)
                    planner = mpc.make_planner(planner_name, settings(samples, args.iterations), action_low=low,
                                               action_high=high, seed=0)
                    cells.append(cell(planner))
                print(f"| {planner_name} | {samples} | " + " | ".join(cells) + " |", flush=True)

    print(f"device: {device}; dynamics: {MEMBERS} members x {args.layers} hidden layers of {args.hidden}; "
          f"h = {HORIZON}; CEM/MPPI: {args.iterations} iterations of m samples\n")

    def agent_step(planner) -> str:
        agent = mpc.CrossDomainMPC(planner, policy, dynamics, decoder, reacher_reward, A_SRC)
        with torch.inference_mode():
            return f"{median_ms(lambda: agent.plan(state), args.repeats, device=device):.1f}"

    table("one control step of the agent (ms)", agent_step)

    for episodes in args.episodes:
        states = torch.randn(episodes, D_TAR, device=device)

        def lockstep_step(planner) -> str:
            agent = mpc.CrossDomainMPC(planner, policy, dynamics, decoder, reacher_reward, A_SRC)
            agent.reset(range(episodes))
            with torch.inference_mode():
                return f"{median_ms(lambda: agent.plan(states), args.repeats, device=device) / episodes:.2f}"

        print()
        table(f"lockstep: one control step of {episodes} episodes together, per episode (ms)", lockstep_step)

    nominal = torch.zeros(HORIZON, A_TAR, device=device)
    noise_only = lambda noise: noise.to(device)  # noqa: E731  (random shooting's candidates: the noise itself)

    def planner_alone(planner) -> str:
        toy = lambda actions: -actions.square().sum((-2, -1))  # noqa: E731
        return f"{median_ms(lambda: planner.plan(nominal, toy, noise_only), args.repeats, device=device):.2f}"

    print()
    table("planners alone, toy score -|actions|^2 (ms)", planner_alone)

    per_candidate = multiply_adds_per_candidate(policy, dynamics, decoder, HORIZON)
    rates = {threads: matmul_rate(threads, device) for threads in args.threads}
    print(f"\ncompute floor of one paper-planner step: {per_candidate / 1e6:.2f} M multiply-adds a candidate; "
          "fp32 matrix-product rate here: " + ", ".join(f"{2 * r / 1e9:.0f} GFLOP/s with {t}" for t, r in rates.items())
          + " thread(s)\n")
    print("| m | multiply-adds | " + " | ".join(f"floor, {t} thread{'s' * (t > 1)} (ms)" for t in args.threads) + " |")
    print("|---|---|" + "---|" * len(args.threads))
    for samples in args.samples:
        work = per_candidate * samples
        print(f"| {samples} | {work / 1e9:.2f} G | " + " | ".join(f"{1e3 * work / rates[t]:.1f}" for t in args.threads)
              + " |", flush=True)


if __name__ == "__main__":
    main()
