"""Screenshots of a notebook's key cells for docs/: figures and widgets, as JupyterLab shows them.

    .venv/bin/python scripts/screenshot_notebook.py [notebooks/gridworld.py] [--out docs/img]

Runs the notebook the way the browser test does (tests/browser.py): `make lab` in a copy of the
project (nothing here is written but the PNGs), Debian's Chromium driven by playwright, Run > Run
All Cells; then one PNG per code cell whose outputs hold a figure or a widget, named after the
notebook and the section heading it sits under (docs/img/gridworld-explore-it-yourself.png).
Needs /usr/bin/chromium (scripts/install_system_deps.sh) and the environment's JupyterLab
settings (`make setup`).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import browser  # noqa: E402  (tests/browser.py)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("notebook", nargs="?", default="notebooks/gridworld.py", help="a notebooks/*.py")
    parser.add_argument("--out", default=str(ROOT / "docs" / "img"), help="where the PNGs go (default docs/img)")
    parser.add_argument("--timeout", type=float, default=900, help="seconds the notebook may run")
    args = parser.parse_args(argv)
    notebook = Path(args.notebook)
    if notebook.parent.name != "notebooks" or notebook.suffix != ".py":
        parser.error(f"{args.notebook}: not a notebooks/*.py")
    for problem in (browser.settings_problem(), None if browser.CHROMIUM.exists() else
                    f"no {browser.CHROMIUM}: run scripts/install_system_deps.sh as root"):
        if problem:
            print(f"screenshot_notebook: {problem}", file=sys.stderr)
            return 1
    with tempfile.TemporaryDirectory(prefix="cdpc-screenshots-") as tmp:
        work = Path(tmp)
        project = browser.copy_project(work / "project")
        # a tall window, so that the tallest cell fits in the notebook's scrolled area whole
        with browser.lab_server(project, work) as lab, browser.chromium(work, height=2400) as context:
            page = browser.open_notebook(context, lab, notebook.name)
            seconds = browser.run_all_cells(page, timeout=args.timeout)
            written = browser.screenshot_key_cells(page, Path(args.out), notebook.stem)
    for path in written:
        print(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)
    print(f"{len(written)} screenshots of {notebook.name} (ran in {seconds:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
