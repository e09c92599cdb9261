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
    """The CPU cores this process may run on (its affinity, not the machine's count)."""
    return len(os.sched_getaffinity(0))
