"""Where each stage of the CDPC pipeline reads and writes, for one task (a domain pair) and seed.

    data/experts/<env>/expert.zip              SAC experts, per env (pi_src; the target expert)
    data/target/<target env>/                  D_tar and the teacher's labels, per env
    data/source/<source env>/                  source rollouts with rewards, per env
    data/tasks/<task>/                         the task's own copy of those (stage task_inputs@TASK):
        source_expert.zip, target_expert.zip       the experts (each with its .sha256)
        target/episodes, target/preferences        D_tar (learners: cdpc.data.load_learner_dataset)
        source/episodes                            source rollouts
    data/cdpc/<task>/seed<k>/models            target dynamics, BC policy, learned source dynamics
    data/cdpc/<task>/seed<k>/decoder_<variant> decoder checkpoints (variant: cdpc, no_pref)
    data/cdpc/<task>/seed<k>/<baseline>        a baseline's models (baselines, dcc, cmd, cat_tr, naive_cdpc)
    metrics/cdpc/<task>/seed<k>/               per-seed metrics, returns and curves of every method
    metrics/cdpc_summary/<task>.json, .csv     aggregated over seeds (stage cdpc_figures)
    figures/cdpc/<task>/                       Fig. 6, 7, 8, 12 and the planner comparison
    metrics/sweeps/<sweep>/<task>/seed<k>/<value>.json   one condition of a sweep (stage sweep_<sweep>@)
    metrics/sweeps/<sweep>.json, .csv          a sweep over seeds, and its figure figures/sweeps/<sweep>
    data/conditions/<sweep>/<value>/           a data sweep's condition (params data_sweeps): its own D_tar
        tasks/<task>/target/                       (beside data/tasks/<task>'s experts and source data)
        cdpc/<task>/seed<k>/                       and all learned from it, as data/cdpc/ holds the main study's
    metrics/conditions/<sweep>/<value>/        its metrics, as metrics/ holds the main study's
    metrics/data_sweeps/<sweep>.json, .csv     a data sweep over seeds; its figures figures/data_sweeps/<sweep>/

Every stage of a task reads its inputs from data/tasks/<task>, so its DVC deps are that
task's files only: `dvc repro evaluate@reacher-3joints-0` trains that task's two experts and
no other, and new data for another task never marks this one's results stale.

One object names all of it, so notebooks never assemble paths by hand. A notebook reads
through `files` and writes through `files.outputs`: the same layout, rooted where this
process may write (the project in a pipeline stage, scratch/ when run by hand: cdpc.paths).

    python -m cdpc.study inputs TASK    # the cmd of stage task_inputs@TASK
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from cdpc.envs.pairs import PAIR_ENV_IDS, env_key
from cdpc.io import DIGEST_SUFFIX, remove_temp_files
from cdpc.paths import output_root


@dataclass(frozen=True)
class TaskFiles:
    """A task's files; under a data `condition` ("SWEEP/VALUE", params data_sweeps), its own D_tar
    and everything learned from it, beside the main study's experts and source data."""

    root: Path
    task: str
    condition: str | None = None

    def __post_init__(self):
        if self.task not in PAIR_ENV_IDS:
            raise ValueError(f"unknown task {self.task!r}; known tasks: {', '.join(PAIR_ENV_IDS)}")
        object.__setattr__(self, "root", Path(self.root))
        object.__setattr__(self, "condition", self.condition or None)  # a notebook's "" is the main study
        if self.condition and (self.condition.count("/") != 1 or not all(self.condition.split("/"))):
            raise ValueError(f"condition {self.condition!r}: expected SWEEP/VALUE, e.g. expert_share/0.5")

    @property
    def outputs(self) -> "TaskFiles":
        """The same files where this process writes: the project in a stage, else its scratch/."""
        return TaskFiles(output_root(self.root), self.task, self.condition)

    def _under_condition(self, top: str) -> Path:
        """data/ or metrics/, or their conditions/SWEEP/VALUE/ folder under a data condition."""
        return self.root / top / ("conditions/" + self.condition if self.condition else "")

    @property
    def source_env(self) -> str:
        return env_key(PAIR_ENV_IDS[self.task][0])

    @property
    def target_env(self) -> str:
        return env_key(PAIR_ENV_IDS[self.task][1])

    @property
    def inputs(self) -> Path:
        """The task's own copy of its experts and datasets (stage task_inputs@TASK)."""
        return self.root / "data" / "tasks" / self.task

    def shared_inputs(self) -> dict[str, Path]:
        """Where the per-env stages write what `inputs` copies: {name in inputs: the source}."""
        data = self.root / "data"
        return {"source_expert.zip": data / "experts" / self.source_env / "expert.zip",
                "target_expert.zip": data / "experts" / self.target_env / "expert.zip",
                "target": data / "target" / self.target_env, "source": data / "source" / self.source_env}

    @property
    def source_expert(self) -> Path:
        return self.inputs / "source_expert.zip"

    @property
    def target_expert(self) -> Path:
        return self.inputs / "target_expert.zip"

    @property
    def target_inputs(self) -> Path:
        """D_tar and its labels: the task's copy, or a data condition's own (its stage <sweep>_data_target)."""
        return (self._under_condition("data") / "tasks" / self.task if self.condition else self.inputs) / "target"

    @property
    def target_dataset(self) -> Path:
        return self.target_inputs / "episodes"

    @property
    def preferences(self) -> Path:
        return self.target_inputs / "preferences"

    @property
    def source_dataset(self) -> Path:
        return self.inputs / "source" / "episodes"

    def run(self, seed: int) -> Path:
        return self._under_condition("data") / "cdpc" / self.task / f"seed{seed}"

    def models(self, seed: int) -> Path:
        return self.run(seed) / "models"

    def decoder(self, seed: int, variant: str) -> Path:
        return self.run(seed) / f"decoder_{variant}"

    def metrics(self, seed: int | None = None) -> Path:
        folder = self._under_condition("metrics") / "cdpc" / self.task
        return folder if seed is None else folder / f"seed{seed}"

    @property
    def target_data_metrics(self) -> Path:
        """What the D_tar stage reports: per target env, or per task under a data condition."""
        if self.condition:
            return self._under_condition("metrics") / "data" / f"{self.task}.json"
        return self.root / "metrics" / "data" / f"{self.target_env}.json"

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

    @property
    def outputs(self) -> "SweepFiles":
        """The same files where this process writes (see TaskFiles.outputs)."""
        return SweepFiles(output_root(self.root), self.sweep)

    def condition(self, task: str, seed: int, value) -> Path:
        return self.root / "metrics" / "sweeps" / self.sweep / task / f"seed{seed}" / f"{condition_name(value)}.json"

    def summary(self, suffix: str) -> Path:
        """The over-seeds summary, `suffix` ".json" or ".csv"."""
        return self.root / "metrics" / "sweeps" / f"{self.sweep}{suffix}"

    @property
    def figure(self) -> Path:
        """The figure's stem (plots.save adds .png and .pdf)."""
        return self.root / "figures" / "sweeps" / self.sweep


@dataclass(frozen=True)
class DataSweepFiles:
    """Where a data sweep (params `data_sweeps.<sweep>`) is summarised: over seeds per value, and its figure.
    Each value's runs are a TaskFiles under the condition `condition(value)`."""

    root: Path
    sweep: str

    @property
    def outputs(self) -> "DataSweepFiles":
        """The same files where this process writes (see TaskFiles.outputs)."""
        return DataSweepFiles(output_root(self.root), self.sweep)

    def condition(self, value) -> str:
        return f"{self.sweep}/{condition_name(value)}"

    def summary(self, suffix: str) -> Path:
        """The over-seeds summary, `suffix` ".json" or ".csv"."""
        return self.root / "metrics" / "data_sweeps" / f"{self.sweep}{suffix}"

    def figure(self, task: str) -> Path:
        """The figure's stem (plots.save adds .png and .pdf)."""
        return self.root / "figures" / "data_sweeps" / self.sweep / task


@dataclass(frozen=True)
class ModelNoiseFiles:
    """Where the model-noise runs (params `model_noise`, Table 3) write: each condition's returns
    on the evaluation episodes, the table over seeds, its figure per task."""

    root: Path

    @property
    def outputs(self) -> "ModelNoiseFiles":
        """The same files where this process writes (see TaskFiles.outputs)."""
        return ModelNoiseFiles(output_root(self.root))

    def condition(self, task: str, seed: int, alpha) -> Path:
        return self.root / "metrics" / "model_noise" / task / f"seed{seed}" / f"{condition_name(alpha)}.json"

    def summary(self, suffix: str) -> Path:
        """The table over seeds, `suffix` ".json" or ".csv"."""
        return self.root / "metrics" / f"model_noise{suffix}"

    def figure(self, task: str) -> Path:
        """The figure's stem (plots.save adds .png and .pdf)."""
        return self.root / "figures" / "model_noise" / task


@dataclass(frozen=True)
class CandidateRankingFiles:
    """Where the within-state ranking of the planner's candidates (`cdpc.candidate_ranking`) writes:
    each run's per-state rows and summary, the summary over seeds, its figure, per task."""

    root: Path
    task: str

    @property
    def outputs(self) -> "CandidateRankingFiles":
        """The same files where this process writes (see TaskFiles.outputs)."""
        return CandidateRankingFiles(output_root(self.root), self.task)

    def run(self, seed: int, suffix: str) -> Path:
        """A learning run's summary (".json") or per-state rows (".csv")."""
        return self.root / "metrics" / "candidate_ranking" / self.task / f"seed{seed}{suffix}"

    def summary(self, suffix: str) -> Path:
        """The summary over seeds, `suffix` ".json" or ".csv"."""
        return self.root / "metrics" / "candidate_ranking" / f"{self.task}{suffix}"

    @property
    def figure(self) -> Path:
        """The figure's stem (plots.save adds .png and .pdf)."""
        return self.root / "figures" / "candidate_ranking" / self.task


def assemble_inputs(files: TaskFiles) -> Path:
    """Copy the task's experts and datasets into files.inputs, whole or not at all."""
    sources = files.shared_inputs()
    missing = [str(path) for path in sources.values() if not path.exists()]
    if missing:
        raise FileNotFoundError(f"task {files.task}: missing {', '.join(missing)}; the expert and data stages make "
                                f"them (`dvc repro task_inputs@{files.task}` runs those first)")
    files.inputs.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(dir=files.inputs.parent, prefix=f".cdpc-tmp-{files.task}."))
    try:
        for name, source in sources.items():
            if source.is_dir():
                shutil.copytree(source, staging / name)
            else:
                for path in (source, source.with_name(source.name + DIGEST_SUFFIX)):
                    shutil.copy2(path, staging / path.name.replace("expert.zip", name))
        remove_temp_files(staging)
        retired = staging.with_name(staging.name + ".old")
        if files.inputs.exists():
            files.inputs.rename(retired)  # kept until the new copy is in place
        staging.rename(files.inputs)
        shutil.rmtree(retired, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return files.inputs


def main(argv: list[str] | None = None) -> int:
    from cdpc import config
    from cdpc.paths import project_root

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] != "inputs":
        print("usage: python -m cdpc.study inputs TASK", file=sys.stderr)
        return 2
    root = project_root()

    def assemble() -> None:
        params = config.load(root / "params.yaml")
        if argv[1] not in params.study.tasks:
            raise config.ParamsError(f"task {argv[1]!r} is not in study.tasks ({', '.join(params.study.tasks)})")
        assemble_inputs(TaskFiles(root, argv[1]))

    return config.exit_code(assemble, FileNotFoundError)


if __name__ == "__main__":
    sys.exit(main())
