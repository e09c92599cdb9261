"""The parallel runner (cdpc.distributed): Ray runs the stages, DVC does their work.

The shared smoke pipeline is itself built by the runner on a local engine of two workers with a
local-folder DVC remote (conftest.py); tests/test_stages.py checks that a plain `dvc repro`
afterwards recomputes nothing. Here: its workspace is what a sequential run gives, a killed
worker is retried and its stage resumes, a failed stage is reported while the others go on,
and a rerun finishes the rest only.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import yaml

from cdpc import distributed
from conftest import dvc, git_init, run_distributed


def lock_entry(project: Path, address: str) -> dict:
    return yaml.safe_load((project / "dvc.lock").read_text())["stages"][address]


def output_hashes(entry: dict) -> dict[str, str]:
    """An entry's outputs and their hashes, less the executed notebooks (they hold run times)."""
    return {out["path"]: out.get("md5") for out in entry["outs"] if not out["path"].endswith(".ipynb")}


def file_hashes(root: Path, folders=("metrics", "figures")) -> dict[str, str]:
    return {str(path.relative_to(root)): hashlib.sha256(path.read_bytes()).hexdigest()
            for folder in folders for path in sorted((root / folder).rglob("*")) if path.is_file()}


def test_the_runner_leaves_the_workspace_clean(smoke_pipeline):
    """Every stage collected: dvc.lock records each, `dvc status` is clean, no checkout is left."""
    assert "Data and pipelines are up to date." in dvc(smoke_pipeline.root, "status")
    stages = yaml.safe_load((smoke_pipeline.root / "dvc.lock").read_text())["stages"]
    assert len(stages) == smoke_pipeline.repro_log.count("Ran stage '")
    assert not any((smoke_pipeline.work_dir / "checkouts").iterdir())  # removed once pushed
    # Each notebook stage's wall time reached the workspace's log, as if it had run there.
    timed = {line.split(",")[0] for line in (smoke_pipeline.root / ".cdpc" / "stage_times.csv").read_text().splitlines()[1:]}
    assert timed == {name for name in stages if not name.startswith("task_inputs@")}  # cdpc.study inputs: no log
    assert "| running: " in smoke_pipeline.repro_log and " waiting, " in smoke_pipeline.repro_log  # the live view


def test_collect_brings_a_finished_run_into_a_workspace(smoke_pipeline, tmp_path):
    """The cluster's step 5: a workspace without a stage's results gets them from the work dir and the remote."""
    project = smoke_pipeline.copy(tmp_path / "project")
    stage = "claims"
    entry = lock_entry(project, stage)
    outputs = {out["path"]: (project / out["path"]).read_bytes() for out in entry["outs"] if (project / out["path"]).is_file()}
    lock = yaml.safe_load((project / "dvc.lock").read_text())
    del lock["stages"][stage]
    (project / "dvc.lock").write_text(yaml.safe_dump(lock, sort_keys=False))
    for path in outputs:
        (project / path).unlink()
    assert stage in dvc(project, "status", stage)
    collected = run_distributed(project, "collect", "--work-dir", str(smoke_pipeline.work_dir),
                                "--remote", str(smoke_pipeline.work_dir / "remote"))
    assert collected.returncode == 0, collected.stderr[-3000:]
    # the one stage it lacks; the others' entries are the run's already
    assert collected.stdout.startswith("collected 1 stages of run ")
    assert f"({len(lock['stages'])} were collected already)" in collected.stdout
    assert lock_entry(project, stage) == entry
    assert {path: (project / path).read_bytes() for path in outputs} == outputs
    assert "Data and pipelines are up to date." in dvc(project, "status")


def test_merged_entries_are_the_bytes_dvc_writes(tmp_path):
    """The runner's dvc.lock merge (a plain load and DVC's dumper) writes what DVC's own
    round-trip edit of the file would."""
    from dvc.utils.serialize import dump_yaml, modify_yaml

    entry = {"cmd": "python -m cdpc.stage claims --condition target_size/4000 and a long line to be wrapped",
             "deps": [{"path": "data/notebooks/conditions/target_size/4000/data_target/reacher-3joints.ipynb",
                       "hash": "md5", "md5": "0" * 32, "size": 3}],
             "params": {"params.yaml": {"a": 1e-05, "b": "on", "c": [0.1, 2], "d": "2.0"}},
             "outs": [{"path": "metrics/claims.json", "hash": "md5", "md5": "1" * 32, "size": 4}]}
    ours, dvcs = tmp_path / "ours", tmp_path / "dvcs"
    for root in (ours, dvcs):
        root.mkdir()
        dump_yaml(str(root / "dvc.lock"), {"schema": "2.0", "stages": {"first": entry}})
    results = [{"address": "claims", "entry": entry}, {"address": "first", "entry": {**entry, "cmd": "changed"}}]
    distributed._merge_entries(ours, results)
    with modify_yaml(str(dvcs / "dvc.lock")) as lock:
        for result in results:
            lock["stages"][result["address"]] = result["entry"]
    assert (ours / "dvc.lock").read_bytes() == (dvcs / "dvc.lock").read_bytes()
    assert not list(ours.glob("*.partial"))


def test_dvc_collects_many_targets_from_one_parse(project_copy, monkeypatch):
    """Within `_dvc_files_parsed_once` DVC loads dvc.yaml once for any number of targets, and
    collects the same stages as without it."""
    import dvc.dvcfile

    project = git_init(project_copy())
    targets = ["models@reacher-3joints-0", "claims"]  # each a parse of the smoke dvc.yaml: ~1.6 s
    load, loads = dvc.dvcfile.load_file, []

    def counted(repo, path, **kwargs):
        loads.append(path)
        return load(repo, path, **kwargs)

    monkeypatch.setattr(dvc.dvcfile, "load_file", counted)
    repo = distributed._repo(project, {"url": str(project / "remote")})
    plain = [[stage.addressing for stage in repo.stage.collect(target)] for target in targets]
    assert len(loads) == len(targets)
    loads.clear()
    with distributed._dvc_files_parsed_once():
        once = [[stage.addressing for stage in repo.stage.collect(target)] for target in targets]
    assert len(loads) == 1 and once == plain == [[target] for target in targets]


def test_a_sequential_rerun_gives_the_same_outputs(smoke_pipeline, tmp_path):
    """`dvc repro --force` of runner-built stages, one after the other, rewrites the same bytes."""
    project = smoke_pipeline.copy(tmp_path / "project")
    before = file_hashes(project)
    stages = ("cdpc_figures@reacher-3joints", "candidate_ranking_figure@reacher-3joints", "claims")
    entries = {stage: output_hashes(lock_entry(project, stage)) for stage in stages}
    dvc(project, "repro", "--force", "--single-item", *stages)  # in this order, one after the other
    assert file_hashes(project) == before
    assert {stage: output_hashes(lock_entry(project, stage)) for stage in stages} == entries


def test_a_killed_worker_is_retried_and_its_stage_resumes(smoke_pipeline, tmp_path):
    """SIGKILL of the Ray worker mid-training: the retry resumes from the checkpoint, same outputs."""
    project = smoke_pipeline.copy(tmp_path / "project")
    stage = "expert_target@Reacher-3joints-v0"
    before = lock_entry(project, stage)
    for out in before["outs"]:  # as on a machine without them: the stage must run
        distributed._remove(project / out["path"])
    shutil.rmtree(project / ".cdpc" / "experts", ignore_errors=True)
    work = tmp_path / "work"
    checkout = work / "checkouts" / "expert_target__Reacher-3joints-v0"
    runner = subprocess.Popen([sys.executable, "-m", "cdpc.distributed", "run", "--workers", "1", "--work-dir",
                               str(work), stage], cwd=project, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    deadline = time.time() + 240
    while not list((checkout / ".cdpc" / "experts").rglob("state.json")):  # its first checkpoint
        assert runner.poll() is None and time.time() < deadline, "no checkpoint before the stage ended"
        time.sleep(0.05)
    attempt = json.loads((checkout / ".cdpc" / "distributed-attempt.json").read_text())
    psutil.Process(attempt["pgid"]).parent().kill()  # the Ray worker that runs the task
    output, _ = runner.communicate(timeout=300)
    assert runner.returncode == 0, output[-3000:]
    assert f"Ran stage '{stage}'" in output
    assert output_hashes(lock_entry(project, stage)) == output_hashes(before)
    executed = (project / "data" / "notebooks" / "expert_target" / "Reacher-3joints-v0.ipynb").read_text()
    resumed = int(executed.split("resumed_from_step=")[1].split(",")[0].split(")")[0])
    assert resumed > 0  # the retry went on from a checkpoint
    assert "Data and pipelines are up to date." in dvc(project, "status", stage)


def test_a_failed_stage_is_reported_and_a_rerun_finishes_the_rest(smoke_pipeline, tmp_path):
    project = smoke_pipeline.copy(tmp_path / "project")
    figures_notebook = project / "notebooks" / "model_noise_table.py"  # claims reads it
    original = figures_notebook.read_text()
    figures_notebook.write_text(original + "\n# %%\nraise RuntimeError('planted failure')\n")
    for stale in ("morphologies", "claims"):  # changes that make the stages stale
        notebook = project / "notebooks" / f"{stale}.py"
        notebook.write_text(notebook.read_text() + "\n# a comment\n")
    work = tmp_path / "work"
    entry_before, morphologies_before = lock_entry(project, "model_noise_table"), lock_entry(project, "morphologies")
    failed = run_distributed(project, "run", "--workers", "2", "--work-dir", str(work), "claims", "morphologies")
    assert failed.returncode == 1
    log = work / "logs" / "model_noise_table.log"
    assert "FAILED stage 'model_noise_table'" in failed.stdout + failed.stderr
    assert str(log) in failed.stdout + failed.stderr and "planted failure" in log.read_text()
    assert "Ran stage 'morphologies'" in failed.stdout + failed.stderr  # independent: it went on
    assert "Ran stage 'claims'" not in failed.stdout + failed.stderr  # it reads the failed stage
    assert "claims: not started" in failed.stdout
    # Nothing of the failed run left its checkout: no pack, no result, the workspace's entry as it was
    # (its outputs are pushed only after DVC has committed a successful run).
    assert not list((work / "packs").glob("model_noise_table*")) and not list((work / "runs").rglob("model_noise_table.json"))
    assert lock_entry(project, "model_noise_table") == entry_before
    # As if the head had stopped before collecting morphologies (it collects every half minute):
    # its workspace entry as the run found it. The rerun collects it, and does not run it again.
    lock = yaml.safe_load((project / "dvc.lock").read_text())
    finished, lock["stages"]["morphologies"] = lock["stages"]["morphologies"], morphologies_before
    (project / "dvc.lock").write_text(yaml.safe_dump(lock, sort_keys=False))
    figures_notebook.write_text(original + "\n# the failure, fixed\n")
    rerun = run_distributed(project, "run", "--workers", "2", "--work-dir", str(work), "claims", "morphologies")
    assert rerun.returncode == 0, rerun.stdout[-3000:] + rerun.stderr[-3000:]
    assert "collected 1 finished stages that run " in rerun.stdout
    assert lock_entry(project, "morphologies") == finished
    ran = {line.split("'")[1] for line in rerun.stdout.splitlines() + rerun.stderr.splitlines()
           if line.startswith("Ran stage '")}
    assert ran == {"model_noise_table", "claims"}
    assert "Data and pipelines are up to date." in dvc(project, "status")


def test_a_stale_stage_gets_the_cached_outputs_of_an_up_to_date_one_it_reads(smoke_pipeline, tmp_path):
    """Its checkout pulls them from the remote (here the default: the workspace's own DVC cache)."""
    project = smoke_pipeline.copy(tmp_path / "project")
    stage = "data_source@Reacher-obsreward-v0"  # reads the source expert, which is up to date
    before = output_hashes(lock_entry(project, stage))
    notebook = project / "notebooks" / "source_data.py"
    notebook.write_text(notebook.read_text() + "\n# a comment\n")
    result = run_distributed(project, "run", "--workers", "1", "--work-dir", str(tmp_path / "work"), stage)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert f"Ran stage '{stage}'" in result.stdout + result.stderr and "1 stages ran, 1 were up to date" in result.stdout
    assert output_hashes(lock_entry(project, stage)) == before
    assert "Data and pipelines are up to date." in dvc(project, "status", stage)


def test_bad_arguments_are_refused_before_anything_runs(smoke_pipeline, tmp_path):
    project = smoke_pipeline.copy(tmp_path / "project")
    zero = run_distributed(project, "run", "--workers", "0")
    assert zero.returncode == 2 and "--workers must be at least 1, got 0" in zero.stderr
    unknown = run_distributed(project, "run", "--remote", "nowhere")
    assert unknown.returncode != 0 and "--remote 'nowhere': no such DVC remote here" in unknown.stderr
    assert not (project / ".cdpc" / "distributed").exists()
    lock_file = project / ".dvc" / "tmp" / "cdpc-distributed.lock"
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_file, "w") as held:  # as a runner that is collecting into this workspace holds it
        held.write("pid 123 on elsewhere")
        held.flush()
        fcntl.flock(held, fcntl.LOCK_EX)
        for command in (["run", "--workers", "1"], ["collect"]):
            second = run_distributed(project, *command)
            assert second.returncode != 0 and "another cdpc.distributed run is collecting into" in second.stderr \
                and "pid 123 on elsewhere" in second.stderr, second.stderr[-2000:]
    assert not (project / ".cdpc" / "distributed").exists()


def test_collect_without_a_run_says_so(tmp_path):
    settings = distributed.Settings(tmp_path / "work", {"url": str(tmp_path / "remote")})
    with pytest.raises(SystemExit, match="no run to collect in .*work"):
        distributed.collect(tmp_path, settings)


def test_plan_orders_each_stage_after_what_it_reads():
    plan = distributed.Plan(upstream={"c": {"a", "b"}, "b": {"a"}, "a": set(), "d": set()}, reads={},
                            stale={"a"}, cached={}, resources={}, lock={})
    order = plan.order()
    assert order.index("a") < order.index("b") < order.index("c") and sorted(order) == ["a", "b", "c", "d"]


def test_plan_submits_the_longest_chain_first():
    """Of the stages ready together, the one with the most (rough) minutes still after it."""
    upstream = {"models": set(), "short": {"models"}, "long": {"models"}, "decoder": {"models"},
                "evaluate": {"decoder"}, "figures": {"short", "long", "evaluate"}}
    minutes = {"models": 2, "short": 1, "long": 5, "decoder": 1, "evaluate": 3, "figures": 0.5}
    plan = distributed.Plan(upstream=upstream, reads={}, stale=set(upstream), cached={}, resources={}, lock={},
                            minutes=minutes)
    assert plan.order() == ["models", "long", "decoder", "evaluate", "short", "figures"]


def test_a_rerun_stage_whose_outputs_did_not_change_spares_its_readers():
    entry = {"outs": [{"path": "data/x", "md5": "1"}, {"path": "data/log.ipynb", "md5": "1"}]}
    new_log = {"outs": [{"path": "data/x", "md5": "1"}, {"path": "data/log.ipynb", "md5": "2"}]}
    new_x = {"outs": [{"path": "data/x", "md5": "2"}, {"path": "data/log.ipynb", "md5": "1"}]}
    assert not distributed._outputs_changed({"entry": entry}, entry, {"data/x"})
    assert not distributed._outputs_changed({"entry": new_log}, entry, {"data/x"})  # a file it does not read
    assert distributed._outputs_changed({"entry": new_x}, entry, {"data/x"})
    assert distributed._outputs_changed({"entry": new_x}, entry, {"data"})  # a folder that holds it
    assert distributed._outputs_changed({"entry": entry}, None, {"data/x"})


def test_stage_times_reach_the_workspace_once(tmp_path):
    header, row, other = "stage,seconds,outcome,finished_utc", "a,1.0,done,t1", "b,2.0,done,t2"
    distributed._add_times(tmp_path, [[header, row]])
    distributed._add_times(tmp_path, [[header, row], [header, other]])  # `collect` after `run`: a again
    assert (tmp_path / ".cdpc" / "stage_times.csv").read_text().splitlines() == [header, row, other]


def test_a_stage_gets_the_threads_of_the_cpus_it_declares(monkeypatch):
    """`meta: cpus` becomes the task's CPUs and its command's OpenMP threads: an evaluation
    stage (`all`) takes every core, as under `dvc repro` in the same shell, where thread counts
    change the last digits of small-batch policy rollouts (cdpc.threads)."""
    assert distributed.stage_cpus("s", "all", 16) == 16 and distributed.stage_cpus("s", 4, 2) == 2
    for bad in (0, "2", 1.5, True):
        try:
            distributed.stage_cpus("evaluate@t-0", bad, 2)
        except SystemExit as refused:
            assert "evaluate@t-0: dvc.yaml meta cpus must be a whole number >= 1 or 'all'" in str(refused)
        else:
            raise AssertionError(f"cpus {bad!r} was accepted")
    # `all`: the largest machine, capped where the driver's shell caps dvc repro's threads
    assert distributed.whole_machine_cpus(16, {}) == 16
    assert distributed.whole_machine_cpus(16, {"OMP_NUM_THREADS": "2"}) == 2
    assert distributed.whole_machine_cpus(2, {"OMP_NUM_THREADS": "8"}) == 2
    # said outright to the command, whatever the worker's environment holds (Ray leaves a set one)
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    env = distributed._stage_env({"MUJOCO_GL": "egl"}, 2)
    assert env["OMP_NUM_THREADS"] == "2" and env["MUJOCO_GL"] == "egl"
    code = "from cdpc.threads import available_cores; print(available_cores())"
    seen = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert seen.stdout.strip() == "2"


def test_the_evaluation_stages_take_a_whole_machine():
    """The stages that only evaluate (lockstep, every core under dvc repro) say so to the runner."""
    stages = yaml.safe_load((Path(__file__).resolve().parents[1] / "dvc.yaml").read_text())["stages"]
    whole = {name for name, spec in stages.items() if (spec.get("meta") or {}).get("cpus") == "all"}
    assert {"evaluate", "expert_share_evaluate", "label_flips_evaluate", "target_size_evaluate",
            "sweep_planner_noise", "sweep_planner_init_std", "model_noise"} <= whole
