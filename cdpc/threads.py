"""Torch's intra-op thread count, set for a block and restored after it.

The study's networks are small (tabular decoders, 256x256 MLPs at batch 128): on the
2-core machines a second intra-op thread only contends, 1.6x to 25x slower (measured in
cdpc.experts and cdpc.gridworld). One thread also leaves the other core to a parallel stage.

The exception is lockstep evaluation (cdpc.rollouts): the planner scores every episode's
candidates at once, a batch large enough that a second thread runs it 1.9-2.1x faster
(README "Speed"), so evaluation blocks run on `available_cores()`. The results do not
depend on the thread count (the same returns with 1 and 2 threads, benchmarks/bench_evaluate.py).
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from typing import Iterator

import torch


@contextmanager
def torch_threads(threads: int = 1) -> Iterator[None]:
    """Run the block with `threads` intra-op threads, then restore the previous count."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def available_cores() -> int:
    """The cores this process may use: OMP_NUM_THREADS when set, else its CPU affinity.

    A runner that starts several stages at once gives each its share through OMP_NUM_THREADS
    (Ray does so by default). It must: OpenMP threads spin while they wait, and with two stages
    of two threads each on two cores one lockstep step of CAT-TR's decoder curve (5 episodes)
    took 3.4 s, where one stage alone takes 25 ms (120x).
    """
    share = os.environ.get("OMP_NUM_THREADS", "").strip()
    return int(share) if share.isdigit() and int(share) > 0 else len(os.sched_getaffinity(0))
