"""Bad input stops before any compute, in one line: values the libraries would refuse (or
train on: inf), and the file-level errors DVC itself reports unclearly.

Pure Python: no stage, no DVC run.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import subprocess
import sys

import pytest
import yaml

from cdpc import config
from conftest import ROOT, params_error as _error

RAW = config.read_yaml(ROOT / "params.yaml")
ONE_LINE_FILES = {  # file-level errors: (content, what the one line must say)
    "unclosed flow list": ("gridworld: [unclosed\n", ":2:1: not valid YAML: expected ',' or ']'"),
    "bad indentation": ("gridworld:\n  seed: 0\n lr: 1\n", ":3:2: not valid YAML: expected <block end>"),
    "unclosed quote": ('gridworld:\n  trajectories: "random\n', ":3:1: not valid YAML: found unexpected end of stream"),
    "control character": ("gridworld:\n  seed: \x07\n", ":2:9: not valid YAML: unacceptable character #x0007"),
    "duplicate key": ("gridworld:\n  lr: 0.1\n  lr: 0.2\n", ":3:3: not valid YAML: duplicate key 'lr'"),
    "empty file": ("", ": the file holds no parameters"),
    "comments only": ("# nothing yet\n", ": the file holds no parameters"),
    "a list at the top": ("- gridworld\n- study\n", ": the top level must be a mapping of sections"),
    "a string at the top": ("gridworld\n", ": the top level must be a mapping of sections"),
}


@pytest.fixture
def raw():
    return copy.deepcopy(RAW)


def _load_error(path) -> str:
    with pytest.raises(config.ParamsError) as info:
        config.load(path)
    message = str(info.value)
    assert "\n" not in message
    return message


def _plant(raw: dict, path: tuple[str, ...], value) -> dict:
    node = raw
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return raw


def _rules(cls: type = None, path: tuple[str, ...] = ()):
    """(path, Rule) of every validated value in params.yaml, nested sections and env mappings included."""
    if cls is None:
        for name, section in config.SECTIONS.items():
            if isinstance(section, config.NamedEntries):  # every entry by its name in params.yaml
                for entry in RAW[name]:
                    yield from _rules(section.entry, (name, entry))
            else:
                yield from _rules(section, (name,))
        return
    for f in dataclasses.fields(cls):
        if "section" in f.metadata:
            yield from _rules(f.metadata["section"], (*path, f.name))
        elif "mapping" in f.metadata:
            node = RAW
            for key in (*path, f.name):
                node = node[key]
            yield (*path, f.name, next(iter(node))), f.metadata["mapping"][1]
        else:
            yield (*path, f.name), f.metadata["rule"]


RULES = list(_rules())
FLOAT_RULES = [path for path, rule in RULES if float in rule.types]
NUMBER_RULES = [path for path, rule in RULES if int in rule.types]
LIST_RULES = [path for path, rule in RULES if list in rule.types]
SEED_KEYS = [path for path, rule in RULES if path[-1] == "seed"]


def _id(path) -> str:
    return ".".join(path)


# ------------------------------------------------------------------ values


@pytest.mark.parametrize("key", ["gridworld.lr", "mpc.noise_std", "decoder.beta_dcc", "experts.sac.learning_rate"])
@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_inf_and_nan_are_refused(raw, key, value):
    message = _error(_plant(raw, tuple(key.split(".")), value))
    assert f"{key} = {value!r}" in message and "finite" in message


@pytest.mark.parametrize("path", FLOAT_RULES, ids=_id)
def test_every_float_rule_wants_a_finite_number(raw, path):
    for value in (math.inf, -math.inf, math.nan):
        assert f"{_id(path)} = {value!r} is not allowed" in _error(_plant(copy.deepcopy(raw), path, value))


@pytest.mark.parametrize("key, value", [("gridworld.seed", True), ("data.transitions", True), ("gridworld.lr", True),
                                        ("preferences.flip_ratio", False), ("study.seeds", [0, True]),
                                        ("experts.sac.net_arch", [256, True]), ("baselines.bc_fractions", [True])])
def test_a_boolean_is_never_a_number(raw, key, value):
    assert f"{key} = {value!r} is not allowed" in _error(_plant(raw, tuple(key.split(".")), value))


@pytest.mark.parametrize("path", NUMBER_RULES + LIST_RULES, ids=_id)
def test_no_rule_takes_a_boolean_for_a_number(raw, path):
    value = [True] if path in LIST_RULES else True
    assert f"{_id(path)} = {value!r} is not allowed" in _error(_plant(raw, path, value))


@pytest.mark.parametrize("path", LIST_RULES, ids=_id)
@pytest.mark.parametrize("element", [["nested"], {"a": 1}, None, "0.1", 7, math.inf])
def test_every_list_checks_its_elements(raw, path, element):
    good = list(raw[path[0]][path[1]] if len(path) == 2 else raw[path[0]][path[1]][path[2]])
    if element == 7 and (path[-1] in ("seeds", "net_arch", "values") or path[-1].endswith("hidden")):
        return  # a fine element of those lists (seeds, values, layer widths)
    value = good[:1] + [element]
    assert f"{_id(path)} = {value!r} is not allowed" in _error(_plant(raw, path, value))


@pytest.mark.parametrize("path", SEED_KEYS, ids=_id)
@pytest.mark.parametrize("value", [2**32, 2**70, -1])
def test_seeds_are_what_numpy_and_torch_accept(raw, path, value):
    message = _error(_plant(raw, path, value))
    assert f"{_id(path)} = {value}" in message and f"[0, {2**32 - 1}]" in message


def test_the_largest_seed_passes(raw):
    for path in SEED_KEYS:
        _plant(raw, path, 2**32 - 1)
    raw["study"]["seeds"] = [0, 2**32 - 1]
    for section in [*raw["sweeps"].values(), *raw["data_sweeps"].values(), raw["model_noise"]]:  # the study's seeds
        section["seeds"] = [0, 2**32 - 1]
    config.parse(raw)
    raw["study"]["seeds"] = [0, 2**32]
    assert f"study.seeds = [0, {2**32}]" in _error(raw)


def test_seed_limit_is_numpys():
    import numpy as np

    np.random.seed(config.SEED_MAX)
    with pytest.raises(ValueError):
        np.random.seed(config.SEED_MAX + 1)


@pytest.mark.parametrize("value", [1.0, 0.0, 1.5])
def test_heldout_fraction_of_one_is_refused(raw, value):
    message = _error(_plant(raw, ("preferences", "heldout_fraction"), value))
    assert f"preferences.heldout_fraction = {value}" in message and "(0, 1)" in message


@pytest.mark.parametrize("fraction", [-0.1, 0.0, 0.001, 0.2, 0.5, 0.9, 0.99, 1.0, 1.2, math.inf, math.nan])
@pytest.mark.parametrize("transitions, n_pairs, n_heldout_pairs", [(10, 28, 1), (10, 29, 1), (10, 1, 2), (40, 50, 6),
                                                                   (1000, 2000, 500), (3, 1, 1)])
def test_preference_settings_mirror_the_library(raw, fraction, transitions, n_pairs, n_heldout_pairs):
    """Accepted iff the section's rules allow it and make_preferences labels a D_tar of `transitions`
    one-step episodes (the most there can be)."""
    import numpy as np

    from cdpc.data.preferences import make_preferences

    raw["preferences"].update(heldout_fraction=fraction, n_pairs=n_pairs, n_heldout_pairs=n_heldout_pairs)
    raw["data"]["transitions"] = transitions
    try:  # the library takes the section as validated: what its rules refuse never reaches it
        settings = config.validate_section("preferences", raw["preferences"])
        make_preferences(np.arange(transitions, dtype=float), settings)
        library = True
    except ValueError:  # ParamsError is one
        library = False
    try:
        config.parse(raw)
        validator = True
    except config.ParamsError as err:
        assert "\n" not in str(err) and "preferences." in str(err)
        validator = False
    assert validator == library


def test_sac_tau_of_zero_is_refused(raw):
    raw["experts"]["sac"]["tau"] = 0.0
    assert "experts.sac.tau = 0.0" in _error(raw)


def test_cat_minibatch_fits_a_rollout(raw):
    raw["cat_tr"].update(n_steps=64, batch_size=128, checkpoint_every=64, timesteps=128)
    assert "cat_tr.batch_size = 128" in _error(copy.deepcopy(raw)) and "cat_tr.n_steps = 64" in _error(copy.deepcopy(raw))
    with pytest.raises(config.ParamsError, match="cat_tr.batch_size = 128"):  # the notebook's check of its section
        config.validate_section("cat_tr", raw["cat_tr"])
    raw["cat_tr"]["batch_size"] = 1  # SB3's PPO asserts batch_size > 1
    assert "cat_tr.batch_size = 1" in _error(raw)


def test_bc_fractions_of_one_percent_would_overwrite_each_other(raw):
    raw["baselines"]["bc_fractions"] = [0.1, 0.104]  # both bc_top_10
    assert "baselines.bc_fractions = [0.1, 0.104]" in _error(raw)


def test_naive_source_pairs_beyond_any_source_dataset(raw):
    raw["data"]["source_transitions"] = 10
    raw["naive_cdpc"]["source_pairs"] = 46  # 10 episodes at most: 45 pairs
    assert "naive_cdpc.source_pairs = 46" in _error(raw)
    raw["naive_cdpc"]["source_pairs"] = 45
    config.parse(raw)


# ------------------------------------------------- lists given as strings (DVC: "'Value' object is not iterable")


@pytest.mark.parametrize("key, value", [("study.seeds", "0, 1, 2"),
                                        ("experts.sac.net_arch", "256, 256"), ("evaluation.planners", "cem"),
                                        ("baselines.bc_fractions", "0.1")])
def test_a_string_for_a_list_names_the_key_and_the_list_form(raw, key, value):
    message = _error(_plant(raw, tuple(key.split(".")), value))
    assert f"{key} = {value!r} is not allowed" in message and f"a YAML list is written [{value}]" in message


def test_a_string_for_a_list_in_the_file(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_text((ROOT / "params.yaml").read_text().replace("seeds: [0, 1, 2, 3, 4]", "seeds: 0, 1, 2, 3, 4", 1))
    message = _load_error(path)
    assert message.startswith(f"{path}: study.seeds = '0, 1, 2, 3, 4' is not allowed")
    assert message.endswith("; a YAML list is written [0, 1, 2, 3, 4]")


# ------------------------------------------------------------------ the file


@pytest.mark.parametrize("case", ONE_LINE_FILES)
def test_file_level_errors_are_one_line(tmp_path, case):
    content, expected = ONE_LINE_FILES[case]
    path = tmp_path / "params.yaml"
    path.write_text(content)
    assert _load_error(path).startswith(f"{path}{expected}")


def test_a_yaml_syntax_error_names_file_line_and_column(tmp_path):
    path = tmp_path / "params.yaml"
    text = (ROOT / "params.yaml").read_text()
    line = text.splitlines().index("  lr: 0.05") + 1
    path.write_text(text.replace("  lr: 0.05", "  lr: [0.05", 1))
    message = _load_error(path)
    assert message.startswith(f"{path}:") and "not valid YAML" in message
    assert f"(while parsing a flow sequence at {line}:7)" in message  # where the unclosed list starts


def test_a_file_that_is_not_utf8(tmp_path):
    path = tmp_path / "params.yaml"
    path.write_bytes(b"\xff\xfe\x00")
    assert _load_error(path).startswith(f"{path}: cannot be read as UTF-8")


def test_yaml_merge_keys_may_still_override(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text("base: &b {a: 1, b: 2}\nchild:\n  <<: *b\n  a: 3\n")
    assert config.read_yaml(path)["child"] == {"a": 3, "b": 2}


@pytest.mark.parametrize("section", list(config.SECTIONS))
def test_a_missing_section_is_named_with_what_it_is(raw, section):
    del raw[section]
    message = _error(raw)
    assert f"missing section {section!r}" in message
    assert config.section_summary(config.SECTIONS[section]) in message


@pytest.mark.parametrize("section, first_line", [
    ("gridworld", "The CII gridworld of Fig. 1 / App. A (stage `gridworld`)."),
    ("sweeps", "Sweeps on validation episodes (stages sweep_<name>@TASK-SEED-VALUE")])
def test_a_missing_section_message_quotes_its_description(raw, section, first_line):
    """The summary written out, for a dataclass section and for the sweeps (NamedEntries)."""
    del raw[section]
    assert first_line in _error(raw)


def test_parse_names_a_non_mapping_top_level():
    assert "top level must be a mapping of sections" in _error(["gridworld"])
    assert "holds no parameters" in _error(None)


def test_messages_are_one_line_even_for_a_key_with_a_line_break(raw):
    raw["gridworld"]["n_inits\nsteps"] = 3
    assert "gridworld.n_inits steps" in _error(raw)
    assert "\n" not in str(config.ParamsError("a\nb\r\nc"))


# ------------------------------------------------------------------ the commands


@pytest.mark.parametrize("case", ["unclosed flow list", "empty file", "a list at the top", "duplicate key"])
def test_check_cli_prints_one_line_and_exits_2(tmp_path, case):
    content, expected = ONE_LINE_FILES[case]
    path = tmp_path / "params.yaml"
    path.write_text(content)
    result = subprocess.run([sys.executable, "-m", "cdpc.config", "check", str(path)], cwd=ROOT,
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stdout == ""
    assert len(result.stderr.splitlines()) == 1, result.stderr
    assert result.stderr.startswith(f"error: {path}{expected}")


def test_make_repro_checks_params_before_dvc():
    lines = (ROOT / "Makefile").read_text().splitlines()
    for target, starter in (("repro", "$(BIN)/python -m cdpc.distributed run"), ("repro-sequential", "$(BIN)/dvc repro")):
        recipe = []
        for line in lines[lines.index(f"{target}: $(STAMP)") + 1:]:
            if not line.startswith("\t"):
                break
            recipe.append(line.strip())
        # the lock check (tests/test_dvc_idle.py), then the params, then DVC (itself, or through the runner)
        assert recipe == ["$(CHECK_IDLE)", "$(BIN)/python -m cdpc.config check", starter], target


@pytest.fixture
def profile_root(tmp_path, monkeypatch):
    """A project root with params.yaml and profiles/, for cdpc-profile; running dvc fails the test."""
    from cdpc import profiles

    (tmp_path / "profiles").mkdir()
    (tmp_path / "params.yaml").write_text((ROOT / "params.yaml").read_text())
    monkeypatch.setattr(profiles, "project_root", lambda: tmp_path)
    monkeypatch.setattr(profiles.subprocess, "run", lambda *a, **k: pytest.fail(f"dvc ran: {a}"))
    return tmp_path


@pytest.mark.parametrize("profile, expected", [
    ({"gridworld": {"lr": math.inf}}, "gridworld.lr = inf"),
    ({"study": {"tasks": "reacher-3joints"}}, "study.tasks = 'reacher-3joints'"),
    ({"preferences": {"heldout_fraction": 1.0}}, "preferences.heldout_fraction = 1.0"),
    ({"study": None}, "study must be a mapping"),
])
def test_profile_command_validates_the_merged_params_before_dvc(profile_root, capsys, profile, expected):
    from cdpc import profiles

    (profile_root / "profiles" / "bad.yaml").write_text(yaml.safe_dump(profile))
    cut = ["--seeds", "0"] + ([] if "study" in profile else ["--tasks", "reacher-3joints"])  # --tasks sets study.tasks
    for argv in (["bad"], ["bad", *cut]):
        assert profiles.main(argv) == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and expected in err, err


@pytest.mark.parametrize("content, expected", [("", "holds no parameters"), ("[a, b]\n", "top level"),
                                               ("study: [\n", "not valid YAML")])
def test_profile_command_on_a_broken_params_file(profile_root, capsys, content, expected):
    from cdpc import profiles

    (profile_root / "profiles" / "smoke.yaml").write_text("gridworld: {n_inits: 20}\n")
    (profile_root / "params.yaml").write_text(content)
    assert profiles.main(["smoke", "--tasks", "reacher-3joints"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and expected in err, err


def test_profile_cut_to_tasks_with_a_section_missing(profile_root, capsys):
    from cdpc import profiles

    raw = copy.deepcopy(RAW)
    del raw["study"]
    (profile_root / "params.yaml").write_text(yaml.safe_dump(raw))
    (profile_root / "profiles" / "smoke.yaml").write_text("gridworld: {n_inits: 20}\n")
    assert profiles.main(["smoke", "--tasks", "reacher-3joints", "--seeds", "0"]) == 2
    assert "missing section 'study'" in capsys.readouterr().err


@pytest.mark.parametrize("task, seed", [("reacher-3joints", 0), ("reacher-3joints", -1), ("reacher-3joints", 2**32),
                                        ("reacher-3joints", True), ("reacher-9joints", 0)])
def test_validate_run_checks_a_notebooks_task_and_seed_as_study_would(task, seed):
    """config.validate_run, the notebooks' one line, says what validating the study section says."""
    def outcome(check):
        try:
            return check()
        except Exception as err:  # an unknown task: the pair registry's KeyError
            return type(err), str(err)

    expected = outcome(lambda: config.validate_section("study", {"tasks": config.task_envs([task]), "seeds": [seed]}))
    assert outcome(lambda: config.validate_run(task, seed)) == expected
