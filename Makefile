# The study's entry points. `make repro` and `make test` each create (or reuse)
# the project virtual environment in .venv, install the pinned stack, register
# the Jupyter kernel papermill runs ("cdpc"), and then do their job.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.cdpc-installed
# Stage commands in dvc.yaml call `python`: make it this environment's, as if activated.
export PATH := $(abspath $(BIN)):$(PATH)
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup repro repro-sequential headline test lab smoke paper clean-venv

$(STAMP): pyproject.toml requirements.lock scripts/install_system_deps.sh scripts/jupyterlab-overrides.json
	bash scripts/install_system_deps.sh
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "cdpc needs Python 3.11, found " + sys.version.split()[0]'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade "pip==26.3"
	$(BIN)/python -m pip install --quiet -c requirements.lock -e .
	$(BIN)/python -m ipykernel install --sys-prefix --name cdpc --display-name "Python (cdpc)"
	# JupyterLab opens notebooks/*.py (jupytext percent scripts) as notebooks on double-click.
	install -D -m 644 scripts/jupyterlab-overrides.json $(VENV)/share/jupyter/lab/settings/overrides.json
	touch $(STAMP)

setup: $(STAMP)

## The main job: the whole pipeline on the profile in params.yaml (default: laptop scale), its
## independent stages at once on every core (cdpc.distributed: a local Ray engine, DVC running
## each stage; `make repro-sequential` is plain `dvc repro`). Checked first, each in one line:
## that no other DVC command runs here (DVC's own refusal names one locked file,
## scripts/check_dvc_idle.py names the stages), then params.yaml (a bad value stops before DVC,
## which fails unclearly on some, e.g. a string for a list).
CHECK_IDLE := $(BIN)/python scripts/check_dvc_idle.py
repro: $(STAMP)
	$(CHECK_IDLE)
	$(BIN)/python -m cdpc.config check
	$(BIN)/python -m cdpc.distributed run
repro-sequential: $(STAMP)
	$(CHECK_IDLE)
	$(BIN)/python -m cdpc.config check
	$(BIN)/dvc repro

## The headline alone: the gridworld (Fig. 1) and reacher-3joints with every method on learning
## seeds 0-2 (Fig. 6, 7, 8, 12 and the summary), as a DVC experiment (cdpc-profile); not the claims
## table, which reads every stage of the study (make repro).
HEADLINE := gridworld cdpc_figures@reacher-3joints
headline: $(STAMP)
	$(CHECK_IDLE)
	$(BIN)/cdpc-profile default --seeds 0 1 2 $(HEADLINE)

## The test suite (smoke profile; both cores, pytest-xdist; 11.0 minutes on a 2-core AMD EPYC in session 18, 12.8 with the set-up).
test: $(STAMP)
	$(BIN)/python -m pytest -n 2 --maxschedchunk 1

## JupyterLab with the project kernel; notebooks/*.py open as notebooks through jupytext
## (notebooks/jupytext.toml: saves write back the same script). LAB_ARGS: extra arguments,
## e.g. make lab LAB_ARGS="--port 8899 --ip 127.0.0.1 --no-browser". As root (a container),
## with --allow-root, which JupyterLab otherwise asks for.
LAB_ARGS ?=
LAB_ROOT := $(if $(filter 0,$(shell id -u)),--allow-root)
lab: $(STAMP)
	$(BIN)/jupyter lab notebooks/ $(LAB_ROOT) $(LAB_ARGS)

## Run the pipeline as a DVC experiment with a profile's overrides.
smoke: $(STAMP)
	$(CHECK_IDLE)
	$(BIN)/cdpc-profile smoke
paper: $(STAMP)
	$(CHECK_IDLE)
	$(BIN)/cdpc-profile paper

clean-venv:
	rm -rf $(VENV)
