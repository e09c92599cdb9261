"""What a method stage leaves for one task and seed: one place that names and writes it.

Every method stage — CDPC's `evaluate` and each baseline's (STAGES, the stages that
`cdpc.methods.METHODS` names) — measures its methods
with the shared protocol (`cdpc.protocol`) and leaves, under metrics/cdpc/TASK/seedS/:

    <stage>.json          task, seed, episodes, the stage's own numbers, and `methods`:
                          {method: {return_mean, return_std, ...per-method extras}}
    <stage>_returns.csv   the true target return of every evaluation episode: method, episode, return
    <stage>_curve.csv     the validation curve along training (Fig. 6), for stages that have one

and its models and checkpoints in data/cdpc/TASK/seedS/<stage>/ (`models_dir`). A method's
name is the key of its row in all three files and in `cdpc.methods.METHODS`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cdpc import methods
from cdpc.io import write_json, write_text
from cdpc.study import TaskFiles

STAGES = methods.stages()
"""The method stages, in the order of the summary's rows (from cdpc.methods.METHODS)."""

CURVES = methods.curve_stages()
"""The stages with a validation curve along training."""


def returns_table(returns: dict[str, np.ndarray]) -> pd.DataFrame:
    """Per-episode returns of each method, tidy: method, episode, return (the returns CSV's layout)."""
    return pd.DataFrame([{"method": method, "episode": episode, "return": float(value)}
                         for method, values in returns.items() for episode, value in enumerate(values)])


def method_metrics(returns: dict[str, np.ndarray], **extra: dict[str, object]) -> dict[str, dict]:
    """{method: {return_mean, return_std, **{name: extra[name][method]}}}: the metrics' `methods`."""
    metrics = {m: {"return_mean": float(np.mean(r)), "return_std": float(np.std(r))} for m, r in returns.items()}
    for name, values in extra.items():
        for method, value in values.items():
            metrics[method][name] = value
    return metrics


@dataclass(frozen=True)
class StageResults:
    """The result files of method stage `stage` (one of STAGES) for `files.task` and `seed`."""

    files: TaskFiles
    seed: int
    stage: str

    def __post_init__(self):
        if self.stage not in STAGES:
            raise ValueError(f"stage must be one of {', '.join(STAGES)}, got {self.stage!r}")

    @property
    def metrics_path(self) -> Path:
        return self.files.metrics(self.seed) / f"{self.stage}.json"

    @property
    def returns_path(self) -> Path:
        return self.files.metrics(self.seed) / f"{self.stage}_returns.csv"

    @property
    def curve_path(self) -> Path | None:
        return self.files.metrics(self.seed) / f"{self.stage}_curve.csv" if self.stage in CURVES else None

    @property
    def models_dir(self) -> Path:
        """Where the stage keeps its models and checkpoints (evaluate trains none)."""
        return self.files.run(self.seed) / self.stage

    def write(self, returns: dict[str, np.ndarray], *, episodes: int, curve: pd.DataFrame | None = None,
              per_method: dict[str, dict] | None = None, **numbers) -> dict:
        """Write the stage's files; returns its metrics.

        returns: method -> per-episode true returns; per_method: name -> {method: value}
        extras of the `methods` rows (e.g. preference_accuracy); numbers: the stage's own
        top-level entries (e.g. final losses), after task, seed and episodes.
        """
        if (curve is None) != (self.curve_path is None):
            raise ValueError(f"stage {self.stage} {'has' if self.curve_path else 'has no'} validation curve")
        metrics = {"task": self.files.task, "seed": self.seed, "episodes": int(episodes), **numbers,
                   "methods": method_metrics(returns, **(per_method or {}))}
        written = StageResults(self.files.outputs, self.seed, self.stage)  # scratch/ outside a stage
        written.files.metrics(self.seed).mkdir(parents=True, exist_ok=True)
        write_text(written.returns_path, returns_table(returns).to_csv(index=False))
        if curve is not None:
            write_text(written.curve_path, curve.to_csv(index=False))
        write_json(written.metrics_path, metrics)
        return metrics

    def exists(self) -> bool:
        return self.metrics_path.exists()

    def read_metrics(self) -> dict:
        return json.loads(self.metrics_path.read_text())

    def read_returns(self) -> pd.DataFrame:
        return pd.read_csv(self.returns_path)

    def read_curve(self) -> pd.DataFrame | None:
        return pd.read_csv(self.curve_path) if self.curve_path else None


def returns_matrix(files: TaskFiles, seeds: list[int], stage: str, method: str) -> pd.DataFrame:
    """`method`'s final returns [seeds, evaluation episodes] from `stage`'s files, rows in `seeds`' order.

    Every method of a task runs the same evaluation episodes, so two such matrices pair cell by
    cell (cdpc.statistics); the episodes must be the same for every seed.
    """
    rows = {}
    for seed in seeds:
        table = StageResults(files, seed, stage).read_returns()
        table = table[table["method"] == method]
        if table.empty:
            raise ValueError(f"{StageResults(files, seed, stage).returns_path}: no returns of method {method!r}")
        rows[seed] = table.set_index("episode")["return"]
    matrix = pd.DataFrame(rows).T
    if matrix.isna().any().any():
        raise ValueError(f"{files.task}, stage {stage}: the seeds ran different evaluation episodes")
    return matrix
