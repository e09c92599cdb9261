"""Run the pipeline as a DVC experiment with a profile's parameters.

    cdpc-profile smoke            # = dvc exp run -S gridworld.n_inits=20 -S ...
    cdpc-profile paper --dry-run  # print the command only
    cdpc-profile paper --tasks reacher-3joints --seeds 0   # part of a profile
    cdpc-profile paper --write    # params.yaml := the profile, nothing run (for cdpc.distributed)

A profile (profiles/<name>.yaml) overrides part of params.yaml. The merged params are
validated first; then every value it changes goes to `dvc exp run` as a `-S key=value`,
so DVC records the experiment (`dvc exp show`) and params.yaml holds the profile's
values afterwards (`git checkout params.yaml` returns to the default profile).
--tasks / --seeds run the profile for those tasks (and only their envs' experts) and seeds:
the paper profile one task at a time, on the hardware at hand. The sweeps and model_noise are
cut to them too.
"""

from __future__ import annotations

import argparse
import copy
import shlex
import subprocess
import sys
from pathlib import Path

import yaml

from cdpc import config
from cdpc.envs.pairs import PAIR_ENV_IDS, env_key, task_envs
from cdpc.paths import project_root


def _hydra_value(value) -> str:
    """A value in DVC's (Hydra's) override grammar."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ",".join(_hydra_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{_hydra_value(v)}" for k, v in value.items()) + "}"
    return str(value)


def _leaves(tree: dict, prefix: str = "", known: dict | None = None) -> list[tuple[str, object]]:
    """(dotted key, value) of every leaf; a mapping that `known` lacks is one leaf, added whole."""
    out = []
    for key, value in tree.items():
        if isinstance(value, dict) and (known is None or isinstance(known.get(key), dict)):
            out += _leaves(value, f"{prefix}{key}.", None if known is None else known[key])
        else:
            out.append((f"{prefix}{key}", value))
    return out


def overrides(base: dict, merged: dict) -> list[str]:
    """DVC `-S` overrides that turn params `base` into `merged` (Hydra's grammar).

    key=value changes a value, +key=value adds a key params.yaml lacks, ~key removes one
    (a profile replaces the env mappings whole).
    """
    base_leaves, merged_leaves = dict(_leaves(base)), dict(_leaves(merged, known=base))
    out = []
    for key, value in merged_leaves.items():
        if key not in base_leaves:
            out.append(f"+{key}={_hydra_value(value)}")
        elif base_leaves[key] != value:
            out.append(f"{key}={_hydra_value(value)}")
    out += [f"~{key}" for key in base_leaves if key not in merged_leaves]
    return out


def restrict(raw: dict, tasks: list[str] | None = None, seeds: list[int] | None = None) -> dict:
    """Params `raw` cut to `tasks` (study.tasks, and the experts of their envs alone) and `seeds`."""
    out = copy.deepcopy(raw)
    # A section or mapping that is missing or not a mapping is left as it is: config.parse,
    # which runs next, names it in one line (a KeyError here would be a traceback).
    study, experts = (out.get(name) if isinstance(out.get(name), dict) else {} for name in ("study", "experts"))
    if tasks:
        unknown = [task for task in tasks if task not in PAIR_ENV_IDS]
        if unknown:
            raise config.ParamsError(f"--tasks: unknown task {', '.join(map(repr, unknown))}; "
                                     f"allowed: {', '.join(PAIR_ENV_IDS)}")
        study["tasks"] = task_envs(dict.fromkeys(tasks))
        needed = {env_key(env_id) for task in tasks for env_id in PAIR_ENV_IDS[task]}
        for steps in ("source_steps", "target_steps"):
            if isinstance(experts.get(steps), dict):
                experts[steps] = {env: n for env, n in experts[steps].items() if env in needed}
    if seeds:
        study["seeds"] = list(seeds)
    # A sweep (and the model-noise runs, and a data sweep) runs on the tasks and seeds the study
    # trains: it keeps those of the cut it names, and one that names none of them runs on the cut's first.
    named = [entry for name in ("sweeps", "data_sweeps") if isinstance(out.get(name), dict) for entry in out[name].values()]
    for sweep in [*named, out.get("model_noise")]:
        for axis, kept in (("tasks", tasks and list(study["tasks"])), ("seeds", seeds and study["seeds"])):
            if kept and isinstance(sweep, dict) and isinstance(sweep.get(axis), list):
                sweep[axis] = [x for x in sweep[axis] if x in kept] or kept[:1]
    return out


def merged_params(root: Path, profile: str, tasks: list[str] | None = None, seeds: list[int] | None = None) -> dict:
    """params.yaml with the profile's overrides, cut to tasks and seeds: validated."""
    merged = restrict(config.load_raw(root / "params.yaml", profile=profile), tasks, seeds)
    config.parse(merged, source=f"params.yaml + profiles/{profile}.yaml")  # validate before running anything
    return merged


def write_params(root: Path, profile: str, tasks: list[str] | None = None, seeds: list[int] | None = None) -> None:
    """params.yaml := the profile (its comments go; `git checkout params.yaml` brings them back)."""
    merged = merged_params(root, profile, tasks, seeds)
    (root / "params.yaml").write_text(yaml.safe_dump(merged, sort_keys=False))


def dvc_command(root: Path, profile: str, extra: list[str] | None = None, tasks: list[str] | None = None,
                seeds: list[int] | None = None) -> list[str]:
    base = config.load_raw(root / "params.yaml")
    merged = merged_params(root, profile, tasks, seeds)
    command = [sys.executable, "-m", "dvc", "exp", "run"]  # the dvc of this environment
    for override in overrides(base, merged):
        command += ["-S", override]
    return command + list(extra or [])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cdpc-profile", description=__doc__.split("\n")[0])
    parser.add_argument("profile", help="a file name in profiles/ without .yaml")
    parser.add_argument("--dry-run", action="store_true", help="print the dvc command, run nothing")
    parser.add_argument("--tasks", nargs="+", metavar="TASK", help="only these tasks (and their envs' experts)")
    parser.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="only these learning seeds")
    parser.add_argument("--write", action="store_true",
                        help="write the profile into params.yaml and run nothing (then: python -m cdpc.distributed run)")
    args, extra = parser.parse_known_args(argv)
    root = project_root()

    def launch() -> int:
        if args.write:
            write_params(root, args.profile, args.tasks, args.seeds)
            print(f"params.yaml := profiles/{args.profile}.yaml (git checkout params.yaml to undo)")
            return 0
        command = dvc_command(root, args.profile, extra, args.tasks, args.seeds)
        print("$ dvc", shlex.join(command[3:]), flush=True)
        return 0 if args.dry_run else subprocess.run(command, cwd=root).returncode

    return config.exit_code(launch)


if __name__ == "__main__":
    sys.exit(main())
