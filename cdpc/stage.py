"""Run one pipeline stage: validate params, then execute its notebook with papermill.

    python -m cdpc.stage gridworld
    python -m cdpc.stage expert_target Reacher-3joints-v0     # a foreach stage: one item
    python -m cdpc.stage decoder reacher-3joints/0/cdpc       # a matrix stage: task/seed[/variant]

This is the `cmd` of every notebook stage in dvc.yaml. It validates the whole of
params.yaml before anything runs (a typo fails in a second, nothing is overwritten),
converts the jupytext source (notebooks/<stage>.py) to a notebook, injects the stage's
parameters into its `parameters` cell, and runs it with `papermill -k cdpc`. The executed
notebook lands in data/notebooks/<stage>.ipynb (<stage>/<item>.ipynb for a foreach
stage) only if every cell ran.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import yaml

from cdpc import config
from cdpc.paths import project_root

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


def _expert_parameters(role: str) -> Callable[[config.Params, str | None], dict]:
    def parameters(params: config.Params, env: str | None) -> dict:
        e = params.experts
        return {"env": env, "role": role, "expert_steps": getattr(e, f"{role}_steps")[env], "seed": e.seed,
                "eval_every": e.eval_every, "eval_episodes": e.eval_episodes,
                "checkpoint_every": e.checkpoint_every, "sac": dataclasses.asdict(e.sac)}

    return parameters


def _target_data_parameters(params: config.Params, env: str | None) -> dict:
    data = config.section_dict(params, "data")
    return {"env": env, "seed": data["seed"], "transitions": data["transitions"], "expert_ratio": data["expert_ratio"],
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
    return {**_split_run(item), "target_models": config.section_dict(params, "target_models"),
            "dcc_form": params.decoder.dcc_form}


def _decoder_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "decoder": config.section_dict(params, "decoder")}


def _evaluate_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "gamma": params.decoder.gamma, "mpc": config.section_dict(params, "mpc"),
            "evaluation": config.section_dict(params, "evaluation"),
            "max_episode_steps": params.data.max_episode_steps}


def _baseline_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "baselines": config.section_dict(params, "baselines"),
            "sac": dataclasses.asdict(params.experts.sac), "episodes": params.evaluation.episodes,
            "max_episode_steps": params.data.max_episode_steps}


def _correspondence_parameters(method: str) -> Callable[[config.Params, str | None], dict]:
    def parameters(params: config.Params, item: str | None) -> dict:
        return {**_evaluate_parameters(params, item), "method": method,
                "settings": config.section_dict(params, method)}

    return parameters


def _cat_parameters(params: config.Params, item: str | None) -> dict:
    return {**_evaluate_parameters(params, item), "cat": config.section_dict(params, "cat")}


def _naive_parameters(params: config.Params, item: str | None) -> dict:
    return {**_split_run(item), "naive": config.section_dict(params, "naive"),
            "evaluation": config.section_dict(params, "evaluation"), "max_episode_steps": params.data.max_episode_steps}


def _figures_parameters(params: config.Params, task: str | None) -> dict:
    return {"task": task, "seeds": list(params.study.seeds)}


STAGES: dict[str, Stage] = {
    "gridworld": Stage("notebooks/gridworld.py", lambda params, _: config.section_dict(params, "gridworld")),
    "expert_source": Stage("notebooks/expert.py", _expert_parameters("source"), items=_sources),
    "expert_target": Stage("notebooks/expert.py", _expert_parameters("target"), items=_targets),
    "data_target": Stage("notebooks/target_data.py", _target_data_parameters, items=_targets),
    "data_source": Stage("notebooks/source_data.py", _source_data_parameters, items=_sources),
    "models": Stage("notebooks/target_models.py", _models_parameters, items=_runs),
    "decoder": Stage("notebooks/decoder.py", _decoder_parameters, items=_decoder_runs),
    "evaluate": Stage("notebooks/evaluate.py", _evaluate_parameters, items=_runs),
    "baselines": Stage("notebooks/baselines.py", _baseline_parameters, items=_runs),
    "dcc": Stage("notebooks/correspondence.py", _correspondence_parameters("dcc"), items=_runs),
    "cmd": Stage("notebooks/correspondence.py", _correspondence_parameters("cmd"), items=_runs),
    "cat_tr": Stage("notebooks/cat_tr.py", _cat_parameters, items=_runs),
    "naive": Stage("notebooks/naive_cdpc.py", _naive_parameters, items=_runs),
    "dcc_check": Stage("notebooks/dcc_check.py",
                       lambda params, _: {name: config.section_dict(params, name) for name in ("dcc_check", "dcc", "cmd")}),
    "cdpc_figures": Stage("notebooks/cdpc_figures.py", _figures_parameters,
                          items=lambda params: list(params.study.tasks)),
}


class StageError(RuntimeError):
    pass


def _check_kernel() -> None:
    from jupyter_client.kernelspec import KernelSpecManager

    if KERNEL not in KernelSpecManager().find_kernel_specs():
        raise StageError(
            f"the Jupyter kernel {KERNEL!r} is not registered; run `make setup` "
            f"(it runs `python -m ipykernel install --sys-prefix --name {KERNEL}`)"
        )


def run(name: str, item: str | None = None, root: Path | None = None, profile: str | None = None) -> Path:
    """Execute stage `name` (for `item`, if a foreach stage) in project `root`.

    Returns the executed notebook's path.
    """
    if name not in STAGES:
        raise StageError(f"unknown stage {name!r}; known stages: {', '.join(STAGES)}")
    stage = STAGES[name]
    root = Path(root) if root is not None else project_root()
    params = config.load(root / "params.yaml", profile=profile)  # raises before any compute
    if stage.items is None and item is not None:
        raise StageError(f"stage {name!r} runs once; it takes no item (got {item!r})")
    if stage.items is not None:
        allowed = stage.items(params)
        if item not in allowed:
            raise StageError(f"stage {name!r} needs an item, one of: {', '.join(allowed)} (got {item!r})")
    _check_kernel()

    import jupytext

    executed = root / EXECUTED_DIR / (f"{name}.ipynb" if item is None else f"{name}/{item}.ipynb")
    executed.parent.mkdir(parents=True, exist_ok=True)  # papermill does not create folders
    with tempfile.TemporaryDirectory(prefix=f"cdpc-{name}-") as tmp:
        source = Path(tmp) / f"{name}.input.ipynb"
        jupytext.write(jupytext.read(root / stage.notebook), source, fmt="ipynb")
        parameters = Path(tmp) / "parameters.yaml"
        parameters.write_text(yaml.safe_dump(stage.parameters(params, item)))
        partial = executed.with_name(f".{executed.stem}.partial.ipynb")
        papermill = [sys.executable, "-m", "papermill"]  # the one in this environment
        # --log-output streams the cells' output (progress bars included) to this terminal.
        command = [*papermill, "-k", KERNEL, "--cwd", str(root), "--log-output", "-f", str(parameters),
                   str(source), str(partial)]
        print("$ papermill", " ".join(command[3:]), flush=True)
        result = subprocess.run(command, cwd=root)
        if result.returncode != 0:
            raise StageError(
                f"stage {name!r} {item or ''} failed in notebook {stage.notebook}; the partly executed "
                f"notebook is {partial.relative_to(root)} (the error is in its last cell)"
            )
        os.replace(partial, executed)
    return executed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cdpc.stage", description="Run one notebook stage.")
    parser.add_argument("stage", help=f"one of: {', '.join(STAGES)}")
    parser.add_argument("item", nargs="?", default=None,
                        help="the item of a foreach stage (an env key, a task, or task/seed[/variant])")
    parser.add_argument("--profile", default=None, help="apply profiles/<name>.yaml on top of params.yaml")
    args = parser.parse_args(argv)
    try:
        run(args.stage, args.item, profile=args.profile)
    except (config.ParamsError, StageError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
