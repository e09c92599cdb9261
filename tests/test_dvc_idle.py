"""`make repro` stops in one line while another DVC command runs in the project (scripts/check_dvc_idle.py).

DVC's own message for the conflict repeats the PID once per locked output and names one of
the stage's output files, whichever it met first; the check names the command and its stages.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import yaml

from conftest import ROOT

CHECK = ROOT / "scripts" / "check_dvc_idle.py"
GIT_ENV = {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}


def check(project) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(CHECK), str(project)], capture_output=True, text=True)


def test_a_running_dvc_repro_is_named_in_one_line(tmp_path):
    """A real `dvc repro` holding its lock, in a small DVC project (any project works the same)."""
    env = {**os.environ, **GIT_ENV}
    dvc = str(ROOT / ".venv" / "bin" / "dvc")
    (tmp_path / "dvc.yaml").write_text(yaml.safe_dump({"stages": {
        # it runs until the test lets it finish (the file `release`)
        "slow": {"cmd": "touch started; while [ ! -f release ]; do sleep 0.1; done; echo done > slow.txt",
                 "outs": ["slow.txt"]},
        "other": {"cmd": "echo other > other.txt", "outs": ["other.txt"]}}}))
    for cmd in (["git", "init", "-q"], [dvc, "init", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "init"]):
        subprocess.run(cmd, cwd=tmp_path, check=True, env=env)
    assert check(tmp_path).returncode == 0  # nothing runs: silent
    running = subprocess.Popen([dvc, "repro", "slow"], cwd=tmp_path, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lock = tmp_path / ".dvc" / "tmp" / "rwlock"
        deadline = time.monotonic() + 60
        # its command has started: DVC holds the stage's lock until it ends (before that, it takes
        # and drops read locks while it checks the stage, and a check could fall in between)
        while not ((tmp_path / "started").is_file() and lock.is_file()
                   and str(tmp_path / "slow.txt") in lock.read_text()):
            assert running.poll() is None and time.monotonic() < deadline, "dvc repro never took its lock"
            time.sleep(0.1)
        busy = check(tmp_path)
        assert busy.returncode == 1
        message = busy.stderr.strip()
        assert "\n" not in message
        assert f"PID {running.pid}" in message and "dvc repro slow" in message
        assert "running stage(s) slow" in message and "other" not in message
        # DVC's own refusal of the same stage, for comparison: it names the locked output file
        second = subprocess.run([dvc, "repro", "slow"], cwd=tmp_path, env=env, capture_output=True, text=True)
        assert second.returncode != 0 and "is busy" in second.stdout + second.stderr
    finally:
        (tmp_path / "release").touch()
        output, _ = running.communicate(timeout=120)
    assert running.returncode == 0, output
    assert check(tmp_path).returncode == 0  # DVC released its lock


def test_a_dead_process_lock_is_ignored(tmp_path):
    """DVC itself forgets the locks of a process that no longer exists: so does the check."""
    dead = subprocess.Popen(["true"])
    dead.wait()
    (tmp_path / ".dvc" / "tmp").mkdir(parents=True)
    entry = {"pid": dead.pid, "cmd": "dvc repro gridworld"}
    (tmp_path / ".dvc" / "tmp" / "rwlock").write_text(json.dumps(
        {"write": {str(tmp_path / "metrics" / "gridworld.json"): entry}, "read": {}}))
    assert check(tmp_path).returncode == 0


def test_the_make_targets_check_before_dvc_starts():
    for target, starter in (("repro", "cdpc.distributed run"), ("repro-sequential", "dvc repro"),
                            ("smoke", "cdpc-profile smoke"), ("paper", "cdpc-profile paper")):
        dry = subprocess.run(["make", "-n", "-C", str(ROOT), target], capture_output=True, text=True,
                             check=True).stdout.splitlines()
        position = next(i for i, line in enumerate(dry) if line.rstrip().endswith(starter))
        assert any("check_dvc_idle.py" in line for line in dry[:position]), target
