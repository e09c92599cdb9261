"""The claims stage: its verdicts follow its rules, and its intervals cover seeds and initial states.

Each test runs the stage in a copy of the project on the committed per-seed metrics of
reacher-3joints, with one baseline's returns replaced by planted ones whose verdict is known.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pandas as pd
import pytest

from cdpc import stage
from conftest import ROOT

TASK = "reacher-3joints"
SEEDS = [0, 1, 2]
STUDY = {"study": {"tasks": {TASK: {"source": "Reacher-obsreward-v0", "target": "Reacher-3joints-v0"}}, "seeds": SEEDS}}


@pytest.fixture
def claims_project(project_copy):
    project = project_copy(profile="smoke", overrides=STUDY)
    shutil.copytree(ROOT / "metrics" / "cdpc" / TASK, project / "metrics" / "cdpc" / TASK)
    for name in ("gridworld.json", "gridworld_runs.csv"):
        shutil.copy(ROOT / "metrics" / name, project / "metrics" / name)
    return project


def plant(project, method: str, returns_of_seed) -> None:
    """Replace `method`'s returns, in its stage's file, by returns_of_seed(seed, cdpc's returns)."""
    for seed in SEEDS:
        run = project / "metrics" / "cdpc" / TASK / f"seed{seed}"
        cdpc = pd.read_csv(run / "evaluate_returns.csv").query("method == 'cdpc'").sort_values("episode")
        planted = returns_of_seed(seed, cdpc["return"].to_numpy())
        (path,) = [p for p in run.glob("*_returns.csv") if method in set(pd.read_csv(p)["method"])]
        table = pd.read_csv(path)
        rows = table["method"] == method
        table.loc[rows, "return"] = planted[table.loc[rows, "episode"].to_numpy()]
        table.to_csv(path, index=False)


def claims(project) -> tuple[dict, pd.DataFrame]:
    stage.run("claims", root=project)
    return (json.loads((project / "metrics" / "claims.json").read_text()),
            pd.read_csv(project / "metrics" / "claims.csv"))


def test_planted_differences_decide_the_verdicts(claims_project):
    """One run (a stage run costs ~15 s) with three planted cases of known verdict."""
    returns = pd.read_csv(claims_project / "metrics" / "cdpc" / TASK / "seed0" / "evaluate_returns.csv")
    states = np.arange((returns["method"] == "cdpc").sum())  # the evaluation episodes the metrics hold
    # BC-top-X%: 1, 2 and 3 below CDPC on every state of every seed: CDPC beats them, exactly
    for gap, method in enumerate(("bc_top_10", "bc_top_20", "bc_top_50"), start=1):
        plant(claims_project, method, lambda seed, cdpc, gap=gap: cdpc - gap)
    # Two differences of mean +0.5 that an interval over one axis only would call certain.
    # Seeds: +1.5 on two seeds, −1.5 on the third, alike on every state (an interval over the
    # initial states alone, e.g. a t-interval of seed-averaged differences, has zero width).
    plant(claims_project, "sac_off_tr", lambda seed, cdpc: cdpc - (1.5 if seed < 2 else -1.5))
    # States: +5 on half the states, −4 on the others, alike for every seed (resampling seeds
    # within each state, as rliable's stratified bootstrap does, has zero width).
    plant(claims_project, "sac_off_rm", lambda seed, cdpc: cdpc - np.where(states < len(states) // 2, 5.0, -4.0))
    summary, table = claims(claims_project)

    beats_bc = f"beats_filtered_bc@{TASK}"
    assert summary["verdicts"][beats_bc] == "holds"
    assert summary["paired_differences"][f"{beats_bc}:bc_top_20"] == pytest.approx({"mean": 2.0, "low": 2.0, "high": 2.0})
    offline = f"beats_offline_rl_with_reward@{TASK}"
    for method in ("sac_off_tr", "sac_off_rm"):
        interval = summary["paired_differences"][f"{offline}:{method}"]
        assert interval["mean"] == pytest.approx(0.5)
        assert interval["low"] < 0 < interval["high"], method
    assert summary["verdicts"][offline] == "does not hold"

    assert set(table["verdict"]) <= {"holds", "does not hold", "not tested"}
    assert sum(summary["verdict_counts"].values()) == len(table)
    assert {"cii_exists@gridworld", f"beats_unsupervised_cdrl@{TASK}", "dataset_size@—"} <= set(summary["verdicts"])
    assert (claims_project / "figures" / "claims" / f"paired_differences_{TASK}.png").stat().st_size > 10_000
    assert "| claim" in (claims_project / "figures" / "claims" / "claims.md").read_text()
