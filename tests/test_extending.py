"""docs/extending.md's worked examples, applied to a copy of the project and run at smoke scale.

Every block of the page that names a `file` is applied in order (a new file, a merge into a
YAML file, or an insertion before or after a line), then the new stages run: the pair's
expert, the baseline, the figure and a sweep condition with its aggregate.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

from conftest import ROOT

DOC = ROOT / "docs" / "extending.md"
BLOCK = re.compile(r"^(`{3,})\w+ \{([^}]*)\}\n(.*?)^\1$", re.M | re.S)
ATTRIBUTE = re.compile(r"""(\w+)(?:=(?:"([^"]*)"|'([^']*)'))?""")
TASK = "reacher-3joints"


def doc_blocks() -> list[tuple[dict, str]]:
    return [({name: double or single for name, double, single in ATTRIBUTE.findall(header)}, text)
            for _, header, text in BLOCK.findall(DOC.read_text())]


def deep_merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def apply(project: Path, attributes: dict, text: str) -> None:
    path = project / attributes["file"]
    if "new" in attributes:
        path.write_text(text)
    elif "merge" in attributes:
        path.write_text(yaml.safe_dump(deep_merge(yaml.safe_load(path.read_text()), yaml.safe_load(text)),
                                       sort_keys=False))
    else:
        anchor = attributes.get("after") or attributes["before"]
        lines = path.read_text().splitlines(keepends=True)
        at = next(i for i, line in enumerate(lines) if line.startswith(anchor))
        lines.insert(at + 1 if "after" in attributes else at, text)
        path.write_text("".join(lines))


def run(project: Path, *command: str) -> str:
    """`python COMMAND` in the copy, in its own process (so it imports the copy's cdpc)."""
    result = subprocess.run([sys.executable, *command], cwd=project, capture_output=True, text=True,
                            env={**os.environ, "PYTHONPATH": str(project)})
    assert result.returncode == 0, f"{' '.join(command)}:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result.stdout


def test_the_page_has_an_example_of_each_and_says_where_it_goes():
    blocks = doc_blocks()
    files = [attributes["file"] for attributes, _ in blocks]
    assert {"cdpc/envs/pairs.py", "notebooks/bc_all.py", "notebooks/fig_bc_all.py", "params.yaml", "dvc.yaml",
            "cdpc/methods.py"} <= set(files)
    for attributes, _ in blocks:
        assert sum(key in attributes for key in ("new", "merge", "after", "before")) == 1, attributes


def test_the_worked_examples_run(smoke_pipeline, tmp_path):
    """On a copy of the shared smoke pipeline: the examples' new stages build on its outputs."""
    project = smoke_pipeline.copy(tmp_path / "project")
    for attributes, text in doc_blocks():
        apply(project, attributes, text)
    assert "ok" in run(project, "-m", "cdpc.config", "check")

    # the pair: the new task is the study's, and its target expert trains
    params = yaml.safe_load((project / "params.yaml").read_text())
    assert "reacher-2joints" in params["study"]["tasks"]
    params["experts"]["target_steps"]["Reacher-2joints-v0"] = 100  # the page's 40000, at smoke scale
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run(project, "-m", "cdpc.stage", "expert_target", "Reacher-2joints-v0")
    assert json.loads((project / "metrics" / "experts" / "Reacher-2joints-v0.json").read_text())["steps"] == 100

    # the baseline (what it and the sweep build on, the copy has: experts, data, models, the
    # decoder): its results where every figure finds them, its method in the table
    run(project, "-m", "cdpc.stage", "bc_all", f"{TASK}/0")
    metrics = json.loads((project / "metrics" / "cdpc" / TASK / "seed0" / "bc_all.json").read_text())
    assert list(metrics["methods"]) == ["bc_all"] and metrics["episodes"] == params["evaluation"]["episodes"]
    assert (project / "data" / "cdpc" / TASK / "seed0" / "bc_all" / "bc_all.pt").is_file()
    assert "'bc_all'" in run(project, "-c", "from cdpc import methods; print(methods.stages())")  # its row: the figures and results.STAGES read it

    # the figure
    run(project, "-m", "cdpc.stage", "fig_bc_all", TASK)
    assert (project / "figures" / "extending" / f"{TASK}.png").stat().st_size > 1000

    # the sweep: both conditions, then its aggregate
    for value in ("10", "25"):
        run(project, "-m", "cdpc.stage", "sweep_planner", f"planner_samples/{TASK}/0/{value}")
    run(project, "-m", "cdpc.stage", "sweep_figures", "planner_samples")
    summary = json.loads((project / "metrics" / "sweeps" / "planner_samples.json").read_text())
    assert summary["key"] == "mpc.samples"

    # the data sweep: its condition's D_tar and what learns from it, then its figure
    condition = "label_count/50"
    for stage_name, item in (("data_target", TASK), ("models", f"{TASK}/0"), ("decoder", f"{TASK}/0/cdpc"),
                             ("evaluate", f"{TASK}/0")):
        run(project, "-m", "cdpc.stage", stage_name, item, "--condition", condition)
    labels = json.loads((project / "metrics" / "conditions" / "label_count" / "50" / "data" / f"{TASK}.json").read_text())
    assert labels["pairs"] == 50
    run(project, "-m", "cdpc.stage", "data_sweep_figure", "label_count")
    summary = json.loads((project / "metrics" / "data_sweeps" / "label_count.json").read_text())
    assert summary["key"] == "preferences.n_pairs" and summary["values"] == [50, params["preferences"]["n_pairs"]]
    assert (project / "figures" / "data_sweeps" / "label_count" / f"{TASK}.png").stat().st_size > 10_000
