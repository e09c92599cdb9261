"""Where each stage of the CDPC pipeline reads and writes, for one task (a domain pair) and seed.

    data/experts/<env>/expert.zip              SAC experts (pi_src; the target expert)
    data/target/<target env>/episodes          D_tar (learners: cdpc.data.load_learner_dataset)
    data/target/<target env>/preferences       the teacher's labels
    data/source/<source env>/episodes          source rollouts with rewards
    data/cdpc/<task>/seed<k>/models            target dynamics, BC policy, learned source dynamics
    data/cdpc/<task>/seed<k>/decoder_<variant> decoder checkpoints (variant: cdpc, no_pref)
    data/cdpc/<task>/seed<k>/<baseline>        a baseline's models (baselines, dcc, cmd, cat_tr, naive)
    metrics/cdpc/<task>/seed<k>/               per-seed metrics, returns and curves of every method
    metrics/cdpc_summary/<task>.json, .csv     aggregated over seeds (stage cdpc_figures)
    figures/cdpc/<task>/                       Fig. 6, 7, 8, 12 and the planner comparison
    metrics/sweeps/<sweep>/<task>/seed<k>/<value>.json   one condition of a sweep (stage sweep_<sweep>@)
    metrics/sweeps/<sweep>.json, .csv          a sweep over seeds, and its figure figures/sweeps/<sweep>

One object names all of it, so notebooks never assemble paths by hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cdpc.envs.pairs import PAIR_ENV_IDS, env_key


@dataclass(frozen=True)
class TaskFiles:
    root: Path
    task: str

    def __post_init__(self):
        if self.task not in PAIR_ENV_IDS:
            raise ValueError(f"unknown task {self.task!r}; known tasks: {', '.join(PAIR_ENV_IDS)}")
        object.__setattr__(self, "root", Path(self.root))

    @property
    def source_env(self) -> str:
        return env_key(PAIR_ENV_IDS[self.task][0])

    @property
    def target_env(self) -> str:
        return env_key(PAIR_ENV_IDS[self.task][1])

    @property
    def source_expert(self) -> Path:
        return self.root / "data" / "experts" / self.source_env / "expert.zip"

    @property
    def target_expert(self) -> Path:
        return self.root / "data" / "experts" / self.target_env / "expert.zip"

    @property
    def target_dataset(self) -> Path:
        return self.root / "data" / "target" / self.target_env / "episodes"

    @property
    def preferences(self) -> Path:
        return self.root / "data" / "target" / self.target_env / "preferences"

    @property
    def source_dataset(self) -> Path:
        return self.root / "data" / "source" / self.source_env / "episodes"

    def run(self, seed: int) -> Path:
        return self.root / "data" / "cdpc" / self.task / f"seed{seed}"

    def models(self, seed: int) -> Path:
        return self.run(seed) / "models"

    def decoder(self, seed: int, variant: str) -> Path:
        return self.run(seed) / f"decoder_{variant}"

    def metrics(self, seed: int | None = None) -> Path:
        folder = self.root / "metrics" / "cdpc" / self.task
        return folder if seed is None else folder / f"seed{seed}"

    def summary(self, suffix: str) -> Path:
        """The over-seeds summary, `suffix` ".json" or ".csv"."""
        return self.root / "metrics" / "cdpc_summary" / f"{self.task}{suffix}"

    @property
    def figures(self) -> Path:
        return self.root / "figures" / "cdpc" / self.task


def condition_name(value) -> str:
    """A sweep value as a path segment and stage-name part: str(), as DVC writes ${item.value}."""
    return str(value)


@dataclass(frozen=True)
class SweepFiles:
    """Where a sweep (params `sweeps.<sweep>`) writes: each condition's returns, its summary, its figure."""

    root: Path
    sweep: str

    def condition(self, task: str, seed: int, value) -> Path:
        return self.root / "metrics" / "sweeps" / self.sweep / task / f"seed{seed}" / f"{condition_name(value)}.json"

    def summary(self, suffix: str) -> Path:
        """The over-seeds summary, `suffix` ".json" or ".csv"."""
        return self.root / "metrics" / "sweeps" / f"{self.sweep}{suffix}"

    @property
    def figure(self) -> Path:
        """The figure's stem (plots.save adds .png and .pdf)."""
        return self.root / "figures" / "sweeps" / self.sweep
