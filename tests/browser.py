"""JupyterLab in a real browser: the project's `make lab` in a copy of the project, driven in Debian's
Chromium by playwright. Shared by tests/test_browser.py and scripts/screenshot_notebook.py.

    with lab_server(copy_project(tmp / "project"), tmp) as lab, chromium(tmp) as context:
        page = open_notebook(context, lab, "gridworld.py")
        run_all_cells(page)

The server is started exactly as a user starts it (`make lab`, LAB_ARGS for a loopback port and a
token; --allow-root as root), in a copy so that nothing in the repository is written: its
results go to the copy's scratch/ (CDPC_STAGE is taken out of its environment, as in a user's
shell), its kernel imports the copy's library, and JupyterLab's own state (user settings,
workspaces, runtime files) lives in a temporary folder, so a developer's ~/.jupyter neither
changes the result nor is changed. The project's settings (the jupytext viewer, autosave off)
come from the environment's overrides.json, which `make setup` installs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Iterator

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")  # Debian's package, installed by scripts/install_system_deps.sh
# Without the networking flags Chromium keeps trying to reach Google's services, which a closed
# network answers with floods of refused connections.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
# What a notebook run in JupyterLab needs of the project, the Makefile and the files its set-up
# target depends on (for `make lab`), and the results folders, to check they stay unchanged.
PROJECT_FILES = ["Makefile", "pyproject.toml", "requirements.lock", "scripts", "dvc.yaml", "params.yaml",
                 "profiles", "notebooks", "cdpc", "metrics", "figures"]
SETTINGS = Path(sys.prefix) / "share" / "jupyter" / "lab" / "settings" / "overrides.json"  # the Makefile's


def copy_project(dest: Path) -> Path:
    """A copy of what JupyterLab and the notebooks use, in `dest` (no data/, .venv, scratch/)."""
    for name in PROJECT_FILES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", ".ipynb_checkpoints"))
        elif src.exists():
            dest.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def settings_problem() -> str | None:
    """Why JupyterLab would not run with the project's settings (None: it would)."""
    wanted = (ROOT / "scripts" / "jupyterlab-overrides.json").read_bytes()
    if not SETTINGS.is_file() or SETTINGS.read_bytes() != wanted:
        return f"{SETTINGS} is not scripts/jupyterlab-overrides.json: run `make setup`"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclasses.dataclass
class Lab:
    url: str  # http://127.0.0.1:PORT
    token: str
    project: Path
    process: subprocess.Popen
    log: Path

    def api(self, path: str, method: str = "GET") -> bytes:
        request = urllib.request.Request(f"{self.url}/api/{path}", method=method,
                                         headers={"Authorization": f"token {self.token}"})
        with urllib.request.urlopen(request, timeout=10) as response:
            return response.read()

    def tail(self, lines: int = 40) -> str:
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])


@contextlib.contextmanager
def lab_server(project: Path, workdir: Path, timeout: float = 120) -> Iterator[Lab]:
    """`make lab` in `project` on a free loopback port with a fresh token, until the block ends.

    The environment's setup is not redone (make -o: the copy names this Python's environment);
    JupyterLab's per-user state goes to `workdir`.
    """
    token = secrets.token_hex(16)
    port = _free_port()
    venv = Path(sys.prefix)
    lab_args = f"--port {port} --ip 127.0.0.1 --no-browser --ServerApp.port_retries=0 --IdentityProvider.token={token}"
    command = ["make", "--no-print-directory", "-C", str(project), "-o", str(venv / ".cdpc-installed"), "lab",
               f"VENV={venv}", f"LAB_ARGS={lab_args}"]
    env = {k: v for k, v in os.environ.items() if k not in ("CDPC_STAGE", "JUPYTER_PATH", "JUPYTER_DATA_DIR")}
    state = workdir / "jupyter"
    env.update(PYTHONPATH=str(project), JUPYTER_CONFIG_DIR=str(state / "config"),
               JUPYTERLAB_SETTINGS_DIR=str(state / "user-settings"),
               JUPYTERLAB_WORKSPACES_DIR=str(state / "workspaces"), JUPYTER_RUNTIME_DIR=str(state / "runtime"),
               JUPYTER_PLATFORM_DIRS="1", IPYTHONDIR=str(state / "ipython"), MPLCONFIGDIR=str(state / "matplotlib"))
    # No news or update checks: they would reach for the internet, and their pop-up covers the page.
    notification = state / "user-settings" / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings"
    notification.parent.mkdir(parents=True, exist_ok=True)
    notification.write_text(json.dumps({"fetchNews": "false", "checkForUpdates": False}))
    log = workdir / "lab.log"
    with open(log, "wb") as out:
        process = subprocess.Popen(command, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                   start_new_session=True)
    lab = Lab(f"http://127.0.0.1:{port}", token, project, process, log)
    try:
        deadline = time.monotonic() + timeout
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"`make lab` exited ({process.returncode}):\n{lab.tail()}")
            try:
                lab.api("status")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"JupyterLab did not answer in {timeout:.0f} s:\n{lab.tail()}")
                time.sleep(0.5)
        yield lab
    finally:
        _stop(lab)


def _stop(lab: Lab) -> None:
    """Shut the server down (its kernels with it), then make sure nothing it started is left."""
    import psutil

    try:
        children = psutil.Process(lab.process.pid).children(recursive=True)  # make, jupyter, the kernels
    except psutil.NoSuchProcess:
        children = []
    with contextlib.suppress(OSError):
        lab.api("shutdown", method="POST")
    try:
        lab.process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(lab.process.pid, signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            lab.process.wait(timeout=10)
    for child in children:  # kernels run in sessions of their own
        with contextlib.suppress(psutil.NoSuchProcess):
            child.kill()
    with contextlib.suppress(ProcessLookupError):
        os.killpg(lab.process.pid, signal.SIGKILL)
    lab.process.wait()


@contextlib.contextmanager
def chromium(workdir: Path, width: int = 1400, height: int = 1000):
    """A playwright browser context in Debian's Chromium with a fresh profile (no browser download)."""
    from playwright.sync_api import sync_playwright

    profile = workdir / "chromium-profile"
    shutil.rmtree(profile, ignore_errors=True)
    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile), executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS,
            viewport={"width": width, "height": height})
        try:
            yield context
        finally:
            context.close()


# ------------------------------------------------------------------ JupyterLab pages


NOTEBOOK = ".jp-NotebookPanel:not(.lm-mod-hidden)"  # the notebook in the main area
CODE_PROMPTS = f"{NOTEBOOK} .jp-CodeCell .jp-InputPrompt"


def open_notebook(context, lab: Lab, path: str, timeout: float = 120):
    """A page with `path` (relative to the server's root, notebooks/) opened by its default viewer."""
    page = context.new_page()
    page.set_default_timeout(timeout * 1000)
    page.goto(f"{lab.url}/lab/tree/{path}?token={lab.token}")
    page.wait_for_selector(f"{NOTEBOOK} .jp-Cell")
    wait_for_kernel(page, lab, timeout)
    return page


def kernel_status(page) -> str:
    """The notebook toolbar's kernel status ("idle", "busy", "starting", ...)."""
    return page.locator(f"{NOTEBOOK} .jp-Notebook-ExecutionIndicator").first.get_attribute("data-status") or ""


def wait_for_kernel(page, lab: Lab, timeout: float = 120) -> None:
    """Until the notebook's kernel has started and both the server and the page see it idle."""
    deadline = time.monotonic() + timeout
    while True:
        sessions = json.loads(lab.api("sessions"))
        states = [s["kernel"]["execution_state"] for s in sessions if s.get("kernel")]
        if states and all(s == "idle" for s in states) and kernel_status(page) == "idle":
            return
        if time.monotonic() > deadline:
            raise TimeoutError(f"kernel not idle after {timeout:.0f} s: server {states}, page {kernel_status(page)!r}")
        time.sleep(0.5)


def menu_command(page, menu: str, label: str) -> None:
    """A JupyterLab command from the menu bar: `menu` > `label` (Run > Run All Cells)."""
    page.locator("#jp-menu-panel").get_by_role("menuitem", name=menu, exact=True).click()
    page.get_by_role("menuitem", name=label, exact=True).click()


def wait_for_prompts(page, count: int, timeout: float = 60) -> None:
    """Wait until `count` code cells show a prompt: under load JupyterLab attaches a notebook's
    cells a while after the first one (a run saw 9 of 18 right after opening)."""
    page.wait_for_function("([s, n]) => document.querySelectorAll(s).length >= n", arg=[CODE_PROMPTS, count],
                           timeout=timeout * 1000)


def prompts(page) -> list[str]:
    """The code cells' execution prompts ("[ ]:", "[*]:", "[3]:"), scrolled out of view or not."""
    return [text.strip() for text in page.locator(CODE_PROMPTS).all_text_contents()]


def run_all_cells(page, timeout: float = 600) -> float:
    """Run > Run All Cells and wait until every code cell has run; the seconds it took.

    Raises with the failing cell's output if one fails (JupyterLab stops the rest).
    """
    start = time.monotonic()
    menu_command(page, "Run", "Run All Cells")
    page.wait_for_function(  # queued cells show [*] at once
        "s => [...document.querySelectorAll(s)].some(p => p.textContent.includes('*'))", arg=CODE_PROMPTS,
        timeout=30_000)
    while True:
        shown = prompts(page)
        if not any("*" in p for p in shown) and kernel_status(page) == "idle":
            break
        if time.monotonic() - start > timeout:
            raise TimeoutError(f"cells still running after {timeout:.0f} s: {shown}")
        time.sleep(1)
    not_run = [i for i, p in enumerate(shown) if not re.fullmatch(r"\[\d+\]:", p)]
    if not_run:
        failed = page.locator(f"{NOTEBOOK} .jp-CodeCell").nth(max(not_run[0] - 1, 0))  # the last that ran
        output = (failed.locator(".jp-Cell-outputArea").text_content() or "")[-3000:]
        raise AssertionError(f"code cell {not_run[0]} of {len(shown)} did not run; the cell before it "
                             f"({shown[max(not_run[0] - 1, 0)]}) ends its output with:\n{output}")
    return time.monotonic() - start


def output_images(page) -> list[dict]:
    """Every image in the notebook's outputs: its natural size."""
    return page.eval_on_selector_all(
        f"{NOTEBOOK} .jp-OutputArea-output img",
        "imgs => imgs.map(i => ({width: i.naturalWidth, height: i.naturalHeight, complete: i.complete}))")


def save(page, path: Path, timeout: float = 30) -> None:
    """Ctrl+S on the notebook, and wait until the server has written `path` (the notebook's file)."""
    before = path.stat().st_mtime_ns
    page.locator(f"{NOTEBOOK} .jp-Cell .jp-InputPrompt").first.click()  # command mode, in the notebook
    page.keyboard.press("Control+s")
    deadline = time.monotonic() + timeout
    while path.stat().st_mtime_ns == before or is_dirty(page):
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path.name} not saved after {timeout:.0f} s")
        time.sleep(0.2)


def open_property_inspector(page) -> None:
    """The right sidebar's property inspector, its Common Tools form unfolded (tags, slide type...)."""
    page.locator(".jp-SideBar.jp-mod-right .lm-TabBar-tab[data-id='jp-property-inspector']").click()
    page.locator("#jp-property-inspector .jp-Collapser-title", has_text="Common Tools").click()
    page.locator("#jp-property-inspector .jp-CellTags").first.wait_for()


def select_cell(page, index: int) -> None:
    """Make the notebook's cell `index` the active one (a click on its prompt: command mode)."""
    page.locator(f"{NOTEBOOK} .jp-Cell").nth(index).locator(".jp-InputPrompt").click()


def is_dirty(page) -> bool:
    """Whether the notebook's tab shows unsaved changes."""
    return page.locator(".lm-TabBar-tab.jp-mod-current.jp-mod-dirty").count() > 0


# ------------------------------------------------------------------ widgets

NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?|[-+]?inf|nan"
SUMMARY_LINE = re.compile(rf"source return: (?:{NUMBER}), DCC loss: (?:{NUMBER})")


def dropdown(page, description: str):
    """The ipywidgets Dropdown labelled `description` in the notebook's outputs: (its <select>, its cell).

    An ipywidgets 8 Dropdown renders as div.widget-dropdown holding label.widget-label (the
    description) and a <select>. Exactly one cell's outputs must hold one.
    """
    label = page.locator("label.widget-label", has_text=re.compile(rf"^\s*{re.escape(description)}\s*$"))
    widget = page.locator(".widget-dropdown", has=label)
    cell = page.locator(f"{NOTEBOOK} .jp-Cell").filter(has=page.locator(".jp-Cell-outputArea", has=widget))
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        cell.first.wait_for(state="attached", timeout=60_000)
    except PlaywrightTimeout:
        raise AssertionError(f"no ipywidgets Dropdown labelled {description!r} in the outputs after 60 s") from None
    if cell.count() != 1:
        raise AssertionError(f"{cell.count()} cells with a dropdown labelled {description!r} in their outputs")
    return cell.locator(".jp-Cell-outputArea .widget-dropdown", has=label).locator("select"), cell


def output_lines(cell, pattern: re.Pattern) -> list[str]:
    """The lines of a cell's text outputs (<pre>, an Output widget's included) that match `pattern` whole."""
    texts = cell.locator(".jp-Cell-outputArea pre").all_text_contents()
    return [line.strip() for text in texts for line in text.splitlines() if pattern.fullmatch(line.strip())]


# ------------------------------------------------------------------ screenshots


def key_cells(page) -> list[tuple[int, str]]:
    """The cells whose outputs show a figure or a widget: (index among the notebook's cells, the
    heading of the section they are in, as a file-name slug; "" before any heading)."""
    found = page.eval_on_selector_all(f"{NOTEBOOK} .jp-Cell", """cells => {
        let heading = "";
        return cells.flatMap((cell, index) => {
            const h = cell.querySelector(".jp-MarkdownOutput :is(h1, h2, h3)");
            if (cell.classList.contains("jp-MarkdownCell") && h) heading = h.textContent;
            const shows = cell.querySelector(".jp-OutputArea-output img, .jp-OutputArea-output .jupyter-widgets");
            return cell.classList.contains("jp-CodeCell") && shows ? [[index, heading]] : [];
        });
    }""")
    return [(index, re.sub(r"[^a-z0-9]+", "-", heading.replace("¶", "").lower()).strip("-")) for index, heading in found]


def screenshot_key_cells(page, out: Path, stem: str) -> list[Path]:
    """A PNG of each key cell's outputs (figures with their captions, widgets): out/STEM-SECTION[-N].png."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for index, slug in key_cells(page):
        name = f"{stem}-{slug}" if slug else stem
        path = out / f"{name}.png"
        n = 1
        while path in written:
            n += 1
            path = out / f"{name}-{n}.png"
        outputs = page.locator(f"{NOTEBOOK} .jp-Cell").nth(index).locator(".jp-Cell-outputWrapper")
        outputs.scroll_into_view_if_needed()
        page.wait_for_timeout(300)  # let images and widgets lay out after the scroll
        outputs.screenshot(path=str(path), animations="disabled")
        written.append(path)
    return written
