"""Run the pipeline as a DVC experiment with a profile's parameters.

    cdpc-profile smoke            # = dvc exp run -S gridworld.n_inits=20 -S ...
    cdpc-profile paper --dry-run  # print the command only

A profile (profiles/<name>.yaml) overrides part of params.yaml. The merged params are
validated first; then every value it changes goes to `dvc exp run` as a `-S key=value`,
so DVC records the experiment (`dvc exp show`) and params.yaml holds the profile's
values afterwards (`git checkout params.yaml` returns to the default profile).
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

from cdpc import config
from cdpc.paths import project_root


def _hydra_value(value) -> str:
    """A value in DVC's (Hydra's) override grammar."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ",".join(_hydra_value(v) for v in value) + "]"
    return str(value)


def _leaves(tree: dict, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for key, value in tree.items():
        if isinstance(value, dict):
            out += _leaves(value, f"{prefix}{key}.")
        else:
            out.append((f"{prefix}{key}", value))
    return out


def overrides(base: dict, merged: dict) -> list[str]:
    """DVC `-S` overrides that turn params `base` into `merged` (Hydra's grammar).

    key=value changes a value, +key=value adds a key params.yaml lacks, ~key removes one
    (a profile replaces the env mappings whole).
    """
    base_leaves, merged_leaves = dict(_leaves(base)), dict(_leaves(merged))
    out = []
    for key, value in merged_leaves.items():
        if key not in base_leaves:
            out.append(f"+{key}={_hydra_value(value)}")
        elif base_leaves[key] != value:
            out.append(f"{key}={_hydra_value(value)}")
    out += [f"~{key}" for key in base_leaves if key not in merged_leaves]
    return out


def dvc_command(root: Path, profile: str, extra: list[str] | None = None) -> list[str]:
    config.load(root / "params.yaml", profile=profile)  # validate before running anything
    base = config.load_raw(root / "params.yaml")
    merged = config.load_raw(root / "params.yaml", profile=profile)
    command = [sys.executable, "-m", "dvc", "exp", "run"]  # the dvc of this environment
    for override in overrides(base, merged):
        command += ["-S", override]
    return command + list(extra or [])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="cdpc-profile", description=__doc__.split("\n")[0])
    parser.add_argument("profile", help="a file name in profiles/ without .yaml")
    parser.add_argument("--dry-run", action="store_true", help="print the dvc command, run nothing")
    args, extra = parser.parse_known_args(argv)
    root = project_root()
    try:
        command = dvc_command(root, args.profile, extra)
    except config.ParamsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("$ dvc", shlex.join(command[3:]), flush=True)
    if args.dry_run:
        return 0
    return subprocess.run(command, cwd=root).returncode


if __name__ == "__main__":
    sys.exit(main())
