"""Run one pipeline stage: validate params, then execute its notebook with papermill.

    python -m cdpc.stage gridworld
    python -m cdpc.stage expert_target Reacher-3joints-v0     # a foreach stage: one item
    python -m cdpc.stage decoder reacher-3joints/0/cdpc       # a matrix stage: task/seed[/variant]
    python -m cdpc.stage sweep_planner planner_noise/reacher-3joints/0/0.05   # sweep/task/seed/value
    python -m cdpc.stage models reacher-3joints/0 --condition expert_share/0.5  # a data sweep's condition

This is the `cmd` of every notebook stage in dvc.yaml. It validates the whole of
params.yaml before anything runs (a typo fails in a second), converts the jupytext source
(notebooks/<stage>.py) to a notebook, injects the stage's parameters into its `parameters`
cell, and runs it with papermill on the `cdpc` kernel. The executed notebook lands in
data/notebooks/<stage>.ipynb (<stage>/<item>.ipynb for a foreach stage).

Nothing is lost. Every output in dvc.yaml is `persist`, so DVC deletes none before the
command; this runner backs them up and restores them unless the notebook ran to the end
(GuardedOutputs). The notebook runs in a session of its own that dies with the runner, even
on SIGKILL; a SIGTERM or Ctrl-C stops it and every process it started before the outputs
are restored. A failure ends in one line: the stage, the cell, the exception. Wall times
go to .cdpc/stage_times.csv, outside anything DVC hashes.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import itertools
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import yaml

from cdpc import config
from cdpc.io import remove_temp_files
from cdpc.paths import STAGE_ENV, in_stage, project_root
from cdpc.study import condition_name

KERNEL = "cdpc"
EXECUTED_DIR = Path("data") / "notebooks"


@dataclass(frozen=True)
class Stage:
    """A notebook and the parameters its `parameters` cell receives.

    parameters(params, item) -> the notebook's parameters. A foreach stage (one run per
    env, say) also names its items: items(params) -> the allowed item names.
    """

    notebook: str  # jupytext percent script, relative to the root
    parameters: Callable[[config.Params, str | None], dict]
    items: Callable[[config.Params], list[str]] | None = None
    resumable: bool = False  # its outputs hold the state a killed run resumes from
    address: Callable[[str], str] | None = None  # an item's DVC name, where it is not NAME@ITEM


def _expert_parameters(role: str) -> Callable[[config.Params, str | None], dict]:
    def parameters(params: config.Params, env: str | None) -> dict:
        e = params.experts
        return {"env": env, "role": role, "expert_steps": getattr(e, f"{role}_steps")[env], "seed": e.seed,
                "eval_every": e.eval_every, "eval_episodes": e.eval_episodes,
                "checkpoint_every": e.checkpoint_every, "sac": dataclasses.asdict(e.sac)}

    return parameters


def _target_data_parameters(params: config.Params, env: str | None) -> dict:
    data = config.section_dict(params, "data")
    return {"env": env, "task": "", "condition": "", "seed": data["seed"], "transitions": data["transitions"], "expert_ratio": data["expert_ratio"],
            "max_episode_steps": data["max_episode_steps"], "preferences": config.section_dict(params, "preferences")}


def _source_data_parameters(params: config.Params, env: str | None) -> dict:
    data = config.section_dict(params, "data")
    return {"env": env, "seed": data["seed"], "transitions": data["source_transitions"],
            "expert_ratio": data["source_expert_ratio"], "max_episode_steps": data["max_episode_steps"]}


def _sources(params: config.Params) -> list[str]:
    return list(params.experts.source_steps)


def _targets(params: config.Params) -> list[str]:
    return list(params.experts.target_steps)


VARIANTS = ("cdpc", "no_pref")
"""Decoders trained per task and seed: CDPC (Eq. 5), and the ablation without L_pref (Fig. 7)."""


def _runs(params: config.Params) -> list[str]:
    return [f"{task}/{seed}" for task in params.study.tasks for seed in params.study.seeds]


def _decoder_runs(params: config.Params) -> list[str]:
    return [f"{run}/{variant}" for run in _runs(params) for variant in VARIANTS]


def _split_run(item: str) -> dict:
    task, seed, *variant = item.split("/")
    return {"task": task, "seed": int(seed), **({"variant": variant[0]} if variant else {})}


def _models_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "condition": "", "target_models": config.section_dict(params, "target_models"),
            "dcc_form": params.decoder.dcc_form}


def _decoder_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "condition": "", "decoder": config.section_dict(params, "decoder")}


def _planner_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "gamma": params.decoder.gamma, "mpc": config.section_dict(params, "mpc"),
            "evaluation": config.section_dict(params, "evaluation"),
            "max_episode_steps": params.data.max_episode_steps}


def _evaluate_parameters(params: config.Params, item: str | None) -> dict:
    # with_ablations: the no-L_pref decoder and the other planners, which a data condition leaves out
    return {**_planner_parameters(params, item), "condition": "", "with_ablations": True}


def _baseline_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "condition": "", "baselines": config.section_dict(params, "baselines"),
            "sac": dataclasses.asdict(params.experts.sac), "episodes": params.evaluation.episodes,
            "max_episode_steps": params.data.max_episode_steps}


def _sac_off_tr_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "condition": "", "gradient_steps": params.baselines.sac_gradient_steps,
            "sac": dataclasses.asdict(params.experts.sac), "episodes": params.evaluation.episodes,
            "max_episode_steps": params.data.max_episode_steps}


def _correspondence_parameters(method: str) -> Callable[[config.Params, str | None], dict]:
    def parameters(params: config.Params, item: str | None) -> dict:
        return {**_planner_parameters(params, item), "condition": "", "method": method,
                "settings": config.section_dict(params, method)}

    return parameters


def _cat_parameters(params: config.Params, item: str | None) -> dict:
    return {**_planner_parameters(params, item), "cat_tr": config.section_dict(params, "cat_tr")}


def _naive_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "naive_cdpc": config.section_dict(params, "naive_cdpc"),
            "evaluation": config.section_dict(params, "evaluation"), "max_episode_steps": params.data.max_episode_steps}


def _figures_parameters(params: config.Params, task: str | None) -> dict:
    return {"task": task, "seeds": list(params.study.seeds)}


def _sweep_conditions(params: config.Params) -> list[str]:
    """SWEEP/TASK/SEED/VALUE: every condition of every sweep, each one stage item."""
    return [f"{name}/{task}/{seed}/{condition_name(value)}" for name, sweep in config.sweeps(params).items()
            for task in sweep.tasks for seed in sweep.seeds for value in sweep.values]


def _sweep_address(item: str) -> str:
    # DVC's matrix cannot take a sweep's axes from its name: each sweep is a stage of its own
    name, condition = item.split("/", 1)
    return f"sweep_{name}@{condition.replace('/', '-')}"


def _sweep_parameters(params: config.Params, item: str | None) -> dict:
    name, task, seed, value = item.split("/")
    sweep = config.sweeps(params)[name]
    return {"sweep": name, "task": task, "seed": int(seed), "key": sweep.key,
            "value": next(v for v in sweep.values if condition_name(v) == value), "methods": list(sweep.methods),
            "episodes": sweep.episodes, "gamma": params.decoder.gamma, "mpc": config.section_dict(params, "mpc"),
            "max_episode_steps": params.data.max_episode_steps}


def _sweep_figures_parameters(params: config.Params, name: str | None) -> dict:
    sweep = config.sweeps(params)[name]
    return {"sweep": name, **dataclasses.asdict(sweep), "current": config.value_of(params, sweep.key)}


STAGES: dict[str, Stage] = {
    "gridworld": Stage("notebooks/gridworld.py", lambda params, _: config.section_dict(params, "gridworld")),
    "expert_source": Stage("notebooks/expert.py", _expert_parameters("source"), items=_sources),
    "expert_target": Stage("notebooks/expert.py", _expert_parameters("target"), items=_targets),
    "data_target": Stage("notebooks/target_data.py", _target_data_parameters, items=_targets),
    "data_source": Stage("notebooks/source_data.py", _source_data_parameters, items=_sources),
    "models": Stage("notebooks/target_models.py", _models_parameters, items=_runs),
    "decoder": Stage("notebooks/decoder.py", _decoder_parameters, items=_decoder_runs, resumable=True),
    "evaluate": Stage("notebooks/evaluate.py", _evaluate_parameters, items=_runs),
    "baselines": Stage("notebooks/baselines.py", _baseline_parameters, items=_runs),
    "sac_off_tr": Stage("notebooks/sac_off_tr.py", _sac_off_tr_parameters, items=_runs),
    "dcc": Stage("notebooks/correspondence.py", _correspondence_parameters("dcc"), items=_runs, resumable=True),
    "cmd": Stage("notebooks/correspondence.py", _correspondence_parameters("cmd"), items=_runs, resumable=True),
    "cat_tr": Stage("notebooks/cat_tr.py", _cat_parameters, items=_runs, resumable=True),
    "naive_cdpc": Stage("notebooks/naive_cdpc.py", _naive_parameters, items=_runs, resumable=True),
    "dcc_check": Stage("notebooks/dcc_check.py",
                       lambda params, _: {name: config.section_dict(params, name) for name in ("dcc_check", "dcc", "cmd")},
                       resumable=True),
    "cdpc_figures": Stage("notebooks/cdpc_figures.py", _figures_parameters,
                          items=lambda params: list(params.study.tasks)),
    "sweep_planner": Stage("notebooks/sweep_planner.py", _sweep_parameters, items=_sweep_conditions,
                           address=_sweep_address),
    "sweep_figures": Stage("notebooks/sweep_figures.py", _sweep_figures_parameters,
                           items=lambda params: list(config.sweeps(params))),
}


CONDITIONED = ("data_target", "models", "decoder", *config.DATA_SWEEP_METHODS)
"""The stages a data sweep runs under each of its conditions (`--condition SWEEP/VALUE`)."""


class StageError(RuntimeError):
    pass


def condition_run(name: str, stage: Stage, params: config.Params, condition: str) -> tuple[config.Params, Callable]:
    """Stage `name` under a data condition: its params (the sweep's key set, its tasks and seeds) and
    its parameters function under the condition. Its D_tar stage runs per task."""
    if name not in CONDITIONED:
        raise StageError(f"stage {name!r} takes no --condition; those that do: {', '.join(CONDITIONED)}")
    under = config.data_condition(params, condition)
    sweep = condition.split("/")[0]
    runs = [block[len(sweep) + 1:] for block in config.data_sweep_stages(sweep, params.data_sweeps[sweep])]
    if name not in runs:
        raise StageError(f"stage {name!r} is not one data sweep {sweep} runs ({', '.join(runs)}: its methods)")

    def parameters(_: config.Params, item: str | None) -> dict:
        if name == "data_target":  # the item is a task: D_tar of its target env
            return {**stage.parameters(under, under.study.tasks[item]["target"]), "task": item,
                    "condition": condition}
        return {**stage.parameters(under, item), "condition": condition,
                **({"with_ablations": False} if name == "evaluate" else {})}

    return under, parameters


def condition_items(name: str, stage: Stage, params: config.Params) -> list[str]:
    """The items of a stage under a data condition (params from `condition_run`)."""
    if name == "data_target":
        return list(params.study.tasks)
    if name == "decoder":  # the CDPC decoder alone: the ablation is the main study's
        return [item for item in stage.items(params) if item.endswith("/cdpc")]
    return stage.items(params)


def _declared_value(params: config.Params, key: str):
    """A params key as a notebook receives it: a section or a subsection as a mapping."""
    value = params
    for part in key.split("."):
        value = getattr(value, part)
    if isinstance(value, dict):  # a section of named entries (sweeps, data_sweeps)
        return {name: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for name, v in value.items()}
    return dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value


def pipeline_stage(root: Path, name: str) -> Stage | None:
    """A stage that dvc.yaml declares and STAGES does not (docs/extending.md): None if there is none.

    Its notebook is notebooks/<name>.py. It runs once, per task (`foreach: ${study.tasks}`), or
    once per item of a `matrix` whose every axis is a params list or mapping (`seed:
    ${study.seeds}`, `alpha: ${model_noise.alphas}`; a mapping gives its keys, as DVC does). Its
    notebook receives each axis's value under the axis's name (the task under `task` for a
    foreach), and every params key its dvc.yaml entry lists, a section under its own name,
    `section.key` under `key`. So a new stage's deps, parameters and items are written once, in
    dvc.yaml.
    """
    path = root / "dvc.yaml"
    entry = (yaml.safe_load(path.read_text()) or {}).get("stages", {}).get(name) if path.is_file() else None
    body = entry.get("do", entry) if isinstance(entry, dict) else None  # a foreach stage's body is under `do`
    if not isinstance(body, dict) or not str(body.get("cmd", "")).startswith(f"python -m cdpc.stage {name}"):
        return None
    notebook = f"notebooks/{name}.py"
    keys = [key for key in body.get("params", []) if isinstance(key, str)]
    matrix, foreach = entry.get("matrix"), entry.get("foreach")
    if foreach is not None:
        matrix = {"task": foreach}
        if foreach != "${study.tasks}":
            raise StageError(f"stage {name!r} in dvc.yaml: a notebook stage without an entry in cdpc.stage.STAGES "
                             "runs once, per task (foreach: ${study.tasks}) or per item of a matrix over params")
    axes = _matrix_axes(name, matrix or {})
    item = "${key}" if foreach is not None else "/".join(f"${{item.{axis}}}" for axis, _ in axes)
    expected_cmd = f"python -m cdpc.stage {name} {item}".strip()
    if body["cmd"].strip() != expected_cmd:  # the runner parses the item in the axes' order
        raise StageError(f"stage {name!r} in dvc.yaml: its cmd must be {expected_cmd!r}, got {body['cmd']!r}")
    clashes = sorted({axis for axis, _ in axes} & {key.split(".")[-1] for key in keys})
    if clashes:
        raise StageError(f"stage {name!r} in dvc.yaml: {clashes} name both a matrix axis and a params key; "
                         "list the key's section instead")

    def items(params: config.Params) -> list[str]:
        return ["/".join(map(condition_name, combo))
                for combo in itertools.product(*(_axis_values(params, key) for _, key in axes))]

    def parameters(params: config.Params, item: str | None) -> dict:
        parts = [] if item is None else item.split("/")
        run_item = {axis: next(v for v in _axis_values(params, key) if condition_name(v) == part)
                    for (axis, key), part in zip(axes, parts)}  # the runner has checked the item is one of items()
        return {**run_item, **{key.split(".")[-1]: _declared_value(params, key) for key in keys}}

    return Stage(notebook, parameters, items=items if axes else None)


def _matrix_axes(name: str, matrix: dict) -> list[tuple[str, str]]:
    """(axis, params key) of each axis of a dvc.yaml matrix, each written `${section.key}`."""
    axes = []
    for axis, spec in matrix.items():
        key = re.fullmatch(r"\$\{([\w.]+)\}", str(spec))
        if key is None:
            raise StageError(f"stage {name!r} in dvc.yaml: matrix axis {axis!r} = {spec!r}: a notebook stage without "
                             "an entry in cdpc.stage.STAGES takes each axis from params, as ${section.key}")
        axes.append((axis, key.group(1)))
    return axes


def _axis_values(params: config.Params, key: str) -> list:
    """The values of a matrix axis: a params list, or a mapping's keys (study.tasks)."""
    try:
        value = _declared_value(params, key)
    except AttributeError:
        raise StageError(f"dvc.yaml: a matrix axis reads params key {key!r}, which params.yaml has not") from None
    if not isinstance(value, (list, dict)):
        raise StageError(f"dvc.yaml: a matrix axis reads params key {key!r} = {value!r}: expected a list or a mapping")
    return list(value)


def stage_spec(name: str, root: Path) -> Stage:
    """The stage `name`: its entry in STAGES, or else the one dvc.yaml declares (`pipeline_stage`)."""
    stage = STAGES.get(name) or pipeline_stage(root, name)
    if stage is None:
        raise StageError(f"unknown stage {name!r}; known stages: {', '.join(STAGES)} (and those dvc.yaml "
                         "declares with `python -m cdpc.stage NAME`)")
    return stage


def _check_kernel() -> None:
    from jupyter_client.kernelspec import KernelSpecManager

    if KERNEL not in KernelSpecManager().find_kernel_specs():
        raise StageError(
            f"the Jupyter kernel {KERNEL!r} is not registered; run `make setup` "
            f"(it runs `python -m ipykernel install --sys-prefix --name {KERNEL}`)"
        )


WORK_DIR = Path(".cdpc")
"""Machine-local state of the runner, neither in git nor in DVC: output backups, the partial
outputs of failed resumable runs, expert checkpoints, stage wall times."""
TIMES_FILE = WORK_DIR / "stage_times.csv"


def dvc_address(name: str, item: str | None, condition: str | None = None) -> str:
    """The DVC name of stage `name` for `item`: DVC's own under `dvc repro` (it sets DVC_STAGE).
    Under a data condition SWEEP/VALUE, the block SWEEP_NAME, whose matrix is sweep, value, then the item's."""
    if os.environ.get("DVC_STAGE"):
        return os.environ["DVC_STAGE"]
    if condition:
        sweep = condition.split("/")[0]
        return f"{sweep}_{name}@{sweep}-{condition.split('/', 1)[1]}-{item.replace('/', '-')}"
    if item is not None and name in STAGES and STAGES[name].address:
        return STAGES[name].address(item)
    return name if item is None else f"{name}@{item.replace('/', '-')}"


def stage_outputs(root: Path, address: str) -> list[Path]:
    """Every output (outs, metrics, plots) dvc.yaml declares for stage `address`, read by DVC."""
    from dvc.repo import Repo
    from dvc.scm import NoSCM

    try:  # reading dvc.yaml needs no git: a copy of the project outside one works too
        with Repo(str(root), scm=NoSCM(str(root)), uninitialized=True) as repo:
            (stage,) = repo.stage.collect(f"{root / 'dvc.yaml'}:{address}")
            return [root / out.def_path for out in stage.outs]
    except Exception as err:  # dvc's StageNotFound, a dvc.yaml that does not parse...
        raise StageError(f"dvc.yaml: cannot read the outputs of stage {address!r}: {err}") from err


class MissingInputError(StageError):
    """A notebook run by hand whose inputs no stage has made yet."""


SMOKE_HINT = "or `make smoke` for tiny inputs of every stage in minutes"


def check_inputs(name: str, item: str | None = None, root: Path | None = None, condition: str | None = None) -> None:
    """Stop a notebook run by hand whose inputs are missing, in one line: the first missing
    input, the `dvc repro` target that makes it, its rough time on the default profile
    (dvc.yaml's `meta: default_minutes` of each stage still to run), and the smoke way.

    A pipeline stage skips the check: DVC has made its deps before it runs.
    """
    if in_stage():
        return
    _one_line_errors_in_notebook()
    from dvc.repo import Repo
    from dvc.scm import NoSCM

    root = project_root() if root is None else Path(root)
    address = dvc_address(name, item, condition)
    with Repo(str(root), scm=NoSCM(str(root)), uninitialized=True) as repo:
        try:
            (stage,) = repo.stage.collect(f"{root / 'dvc.yaml'}:{address}")
        except Exception as err:
            raise StageError(f"dvc.yaml has no stage {address!r} (stage {name}, item {item})") from err
        missing = [dep for dep in stage.deps if not Path(dep.fs_path).exists()]
        if not missing:
            return
        graph = repo.index.graph  # the whole pipeline, only now: an edge runs from a stage to one it depends on
        path = Path(missing[0].fs_path)
        maker = next((stage for stage in graph
                      if any(path == Path(out.fs_path) or Path(out.fs_path) in path.parents for out in stage.outs)),
                     None)
        if maker is None:
            raise MissingInputError(f"missing input {path.relative_to(root)}, which no stage of dvc.yaml makes")
        upstream, todo = {maker}, [maker]
        while todo:
            for dependency in graph.successors(todo.pop()):
                if dependency not in upstream:
                    upstream.add(dependency)
                    todo.append(dependency)
        to_run = [stage for stage in upstream if any(not Path(out.fs_path).exists() for out in stage.outs)]
    minutes = sum((stage.meta or {}).get("default_minutes", 0) for stage in to_run)
    raise MissingInputError(
        f"missing input {path.relative_to(root)}: `dvc repro {maker.name}` makes it "
        f"(about {max(1, round(minutes))} min on the default profile, {len(to_run)} stage(s)), {SMOKE_HINT}")


def _one_line_errors_in_notebook() -> None:
    """In a notebook run by hand, show cdpc's own errors (a bad parameter, a missing input) as
    their one line instead of a traceback; the cell still fails, so Run All stops there."""
    try:
        from IPython import get_ipython
    except ImportError:
        return
    shell = get_ipython()
    if shell is None:
        return

    def one_line(shell, kind, error, traceback, tb_offset=None):
        print(f"{kind.__name__}: {error}", file=sys.stderr)

    shell.set_custom_exc((config.ParamsError, StageError), one_line)


class GuardedOutputs:
    """A stage's outputs, replaced only by a successful run.

    `begin` backs every output up (in .cdpc/backup) before the notebook starts; `commit`
    drops the backup, `roll_back` puts it back. A non-resumable stage starts from no outputs,
    as DVC would give it; a resumable one starts from its last outputs, or from the ones a
    failed run left (kept in .cdpc/partial), so that it goes on where that run stopped. A
    runner killed outright leaves its backup behind: the next `begin` rolls that run back.
    """

    def __init__(self, root: Path, address: str, paths: list[Path], resumable: bool) -> None:
        self.root, self.paths, self.resumable = root, paths, resumable
        folder = address.replace("/", "_")
        self.backup = root / WORK_DIR / "backup" / folder
        self.partial = root / WORK_DIR / "partial" / folder

    def _inside(self, base: Path, path: Path) -> Path:
        return base / path.relative_to(self.root)

    def begin(self) -> None:
        if self.backup.exists():  # a runner that died without cleaning up
            self.roll_back()
        self.backup.mkdir(parents=True)
        for path in self.paths:
            if path.exists():
                _copy(path, self._inside(self.backup, path))
        if self.resumable and self.partial.exists():
            for path in self.paths:
                _remove(path)
                if self._inside(self.partial, path).exists():
                    _move(self._inside(self.partial, path), path)
            shutil.rmtree(self.partial)
        elif not self.resumable:
            for path in self.paths:
                _remove(path)
        for path in self.paths:
            remove_temp_files(path)

    def commit(self) -> None:
        for path in self.paths:
            remove_temp_files(path)
        shutil.rmtree(self.backup)

    def roll_back(self) -> None:
        if self.resumable:
            shutil.rmtree(self.partial, ignore_errors=True)
        for path in self.paths:
            if self.resumable and path.exists():
                remove_temp_files(path)
                _move(path, self._inside(self.partial, path))
            _remove(path)
            if self._inside(self.backup, path).exists():
                _move(self._inside(self.backup, path), path)
        shutil.rmtree(self.backup)


def _copy(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    if source.is_dir():
        shutil.copytree(source, target, symlinks=True)
    else:
        shutil.copy2(source, target)


def _move(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    os.replace(source, target)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _die_with_parent() -> None:
    """In the child, before exec: be killed when the runner dies, even by SIGKILL (Linux)."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass  # not Linux: a SIGTERM to the runner still takes the children with it


def _descendants(pid: int) -> list[int]:
    """Every process below `pid` (the kernel runs in a session of its own, so not its group)."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def _kill_tree(process: subprocess.Popen) -> None:
    """Stop the notebook's process and everything it started (papermill, the kernel)."""
    for pid in [process.pid, *_descendants(process.pid)]:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    process.wait()


def _execute_notebook(source: str, executed: str, parameters: str, cwd: str) -> None:
    """The child's work: papermill, whose failure the parent reports in one line."""
    import papermill

    try:
        # log_output streams the cells' output (progress bars included) to this terminal. Once every
        # cell has run, nothing is left for the kernel to do: stopping it at once, instead of waiting
        # for its interpreter to wind down (torch loaded), saves 1-3 s a stage.
        papermill.execute_notebook(source, executed, parameters=yaml.safe_load(Path(parameters).read_text()),
                                   kernel_name=KERNEL, cwd=cwd, log_output=True, shutdown_kernel="immediate")
    except papermill.PapermillExecutionError:
        sys.exit(1)  # the error is in the executed notebook; the parent prints it


def _notebook_error(executed: Path) -> str:
    """'ExceptionName: message' of the first failed cell of a partly executed notebook."""
    import nbformat

    try:
        notebook = nbformat.read(executed, as_version=4)
    except Exception:
        return "the notebook did not start (see the log above)"
    for index, cell in enumerate(notebook.cells):
        for output in cell.get("outputs", []):
            if output.get("output_type") == "error":
                message = str(output.get("evalue", "")).strip().splitlines() or [""]
                return f"cell {index}: {output.get('ename')}: {message[0]}"
    return "the kernel stopped without an error (killed?)"


def _record_time(root: Path, address: str, seconds: float, outcome: str) -> None:
    """Wall times go to a machine-local log, never into a file DVC hashes."""
    path = root / TIMES_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    with path.open("a") as log:
        if new:
            log.write("stage,seconds,outcome,finished_utc\n")
        finished = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        log.write(f"{address},{seconds:.1f},{outcome},{finished}\n")


class _Interrupted(Exception):
    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def run(name: str, item: str | None = None, root: Path | None = None, profile: str | None = None,
        condition: str | None = None) -> Path:
    """Execute stage `name` (for `item`, if a foreach stage) in project `root`, under a data
    `condition` SWEEP/VALUE if one is given (`condition_run`).

    Validates every parameter first, then guards the stage's outputs (GuardedOutputs): a
    failed, interrupted or killed run leaves the outputs of the last successful one.
    Returns the executed notebook's path.
    """
    root = Path(root) if root is not None else project_root()
    stage = stage_spec(name, root)
    params = config.load(root / "params.yaml", profile=profile)  # raises before any compute
    parameters = stage.parameters
    if condition:
        params, parameters = condition_run(name, stage, params, condition)
    if stage.items is None and item is not None:
        raise StageError(f"stage {name!r} runs once; it takes no item (got {item!r})")
    if stage.items is not None:
        allowed = condition_items(name, stage, params) if condition else stage.items(params)
        if item not in allowed:
            raise StageError(f"stage {name!r}{f' under condition {condition}' if condition else ''} needs an item, "
                             f"one of: {', '.join(allowed)} (got {item!r})")
    _check_kernel()
    address = dvc_address(name, item, condition)
    outputs = GuardedOutputs(root, address, stage_outputs(root, address), stage.resumable)

    import jupytext

    folder = root / EXECUTED_DIR / ("conditions/" + condition if condition else "")
    executed = folder / (f"{name}.ipynb" if item is None else f"{name}/{item}.ipynb")
    partial = executed.with_name(f".{executed.stem}.partial.ipynb")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix=f"cdpc-{name}-") as tmp:
        source = Path(tmp) / f"{name}.input.ipynb"
        notebook = jupytext.read(root / stage.notebook)
        # a notebook written as a plain percent script (no jupytext header) runs on the project kernel too
        notebook.metadata.setdefault("kernelspec", {"display_name": "Python (cdpc)", "language": "python",
                                                    "name": KERNEL})
        jupytext.write(notebook, source, fmt="ipynb")
        parameters_file = Path(tmp) / "parameters.yaml"
        parameters_file.write_text(yaml.safe_dump(parameters(params, item)))
        child = [sys.executable, "-c", "import sys; from cdpc.stage import _execute_notebook; "
                 "_execute_notebook(*sys.argv[1:])", str(source), str(partial), str(parameters_file), str(root)]
        print(f"$ papermill -k {KERNEL} {stage.notebook} {partial.relative_to(root)}  # {address}", flush=True)

        def interrupt(signum, frame):
            raise _Interrupted(signum)

        handlers = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
        process = None
        try:
            outputs.begin()
            executed.parent.mkdir(parents=True, exist_ok=True)
            # STAGE_ENV: the notebook writes the project's results, not scratch/ (cdpc.paths)
            process = subprocess.Popen(child, cwd=root, start_new_session=True, preexec_fn=_die_with_parent,
                                       env={**os.environ, STAGE_ENV: address})
            returncode = process.wait()
        except BaseException as err:
            if process is not None:
                _kill_tree(process)
            outputs.roll_back()
            _record_time(root, address, time.perf_counter() - start, "interrupted")
            if isinstance(err, _Interrupted):
                raise StageError(f"stage {address} stopped by {err}; its outputs are those of its last "
                                 "successful run" + (" (its progress is kept for the next run)" if stage.resumable
                                                     else "")) from None
            raise
        finally:
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
        if returncode != 0:
            outputs.roll_back()
            _record_time(root, address, time.perf_counter() - start, "failed")
            raise StageError(f"stage {address} failed in {stage.notebook}, {_notebook_error(partial)} "
                             f"(outputs left as they were; the partly executed notebook: {partial.relative_to(root)})")
        os.replace(partial, executed)
        outputs.commit()
        _record_time(root, address, time.perf_counter() - start, "done")
    return executed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cdpc.stage", description="Run one notebook stage.")
    parser.add_argument("stage", help=f"one of: {', '.join(STAGES)}")
    parser.add_argument("item", nargs="?", default=None,
                        help="the item of a foreach stage (an env key, a task, task/seed[/variant], "
                             "or sweep/task/seed/value)")
    parser.add_argument("--profile", default=None, help="apply profiles/<name>.yaml on top of params.yaml")
    parser.add_argument("--condition", default=None,
                        help="SWEEP/VALUE: run under that value of a data sweep (params data_sweeps)")
    args = parser.parse_args(argv)
    return config.exit_code(lambda: run(args.stage, args.item, profile=args.profile, condition=args.condition),
                            StageError)


if __name__ == "__main__":
    sys.exit(main())
