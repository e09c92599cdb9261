"""The compute floor that benchmarks/bench_mpc.py reports rests on its multiply-add count."""

from __future__ import annotations

import importlib.util

from cdpc.models import BCPolicy, EnsembleDynamics, StateDecoder
from conftest import ROOT


def _bench_mpc():
    spec = importlib.util.spec_from_file_location("bench_mpc", ROOT / "benchmarks" / "bench_mpc.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_multiply_adds_of_a_control_step_by_hand():
    bench = _bench_mpc()
    policy, decoder = BCPolicy(13, 3), StateDecoder(13, 10)
    bc = 13 * 64 + 64 * 128 + 128 * 64 + 64 * 32 + 32 * 3  # the BC MLP 64-128-64-32
    lstm_and_head = 4 * 128 * (13 + 128) + 128 * 64 + 64 * 10  # a step of the LSTM(128) and its head
    for layers, hidden, member in ((3, 200, 16 * 200 + 2 * 200 * 200 + 200 * 13),
                                   (5, 250, 16 * 250 + 4 * 250 * 250 + 250 * 13)):
        dynamics = EnsembleDynamics(13, 3, members=5, hidden=hidden, layers=layers)
        expected = 20 * (bc + member) + 21 * lstm_and_head  # h steps of BC + one member, h + 1 decoder steps
        assert bench.multiply_adds_per_candidate(policy, dynamics, decoder, horizon=20) == expected
    assert expected == 7_233_704  # the authors' model size: the 7.23 M the README quotes
