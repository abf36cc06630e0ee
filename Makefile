# endolab: every set-up step lives here, so a fresh machine with only python3 needs nothing else.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-$(shell cat pyproject.toml | cksum | cut -d' ' -f1)
NOTEBOOKS := $(sort $(wildcard notebooks/[0-9]*.ipynb))
# The headless targets draw without a screen; make lab (a user's JupyterLab) unsets both for its kernels.
export MPLBACKEND := Agg
export PYVISTA_OFF_SCREEN := true
# Debian's Chromium, which make test-browser drives through Playwright (it downloads no browser itself)
CHROMIUM := /usr/bin/chromium
# JupyterLab refuses to start as root (containers, CI) unless told
ALLOW_ROOT = $(if $(filter 0,$(shell id -u)),--allow-root)

.PHONY: help venv lint test test-fast test-browser test-opencv4 fuzz reproduce lab bench clean

help:  ## list the targets
	@grep -E '^[a-z0-9-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-13s %s\n", $$1, $$2}'

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip 'setuptools>=77'  # the build backend pyproject.toml names: tests/test_install.py builds a wheel without isolation
	$(PY) -m pip install --quiet -e '.[dev]'
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	@rm -f $(VENV)/.installed-* && touch $@

venv: $(STAMP)  ## create .venv and install endolab with all extras

# The Python sources the linters check (ruff also formats Markdown and notebooks, which are not checked yet).
LINT_PATHS := endolab tests benchmarks

# The modules type-checked strictly (every function annotated; pyproject.toml [tool.mypy]).
TYPED_PATHS := endolab/se3.py endolab/camera.py endolab/distortion.py endolab/solvers

# CI runs this before make test (.ci/run). Every checker is one line of the recipe.
lint: $(STAMP)  ## ruff check, ruff format --check and mypy (strict on se3, camera, distortion, solvers), as CI runs them
	$(VENV)/bin/ruff check $(LINT_PATHS)
	$(VENV)/bin/ruff format --check $(LINT_PATHS)
	$(VENV)/bin/mypy $(TYPED_PATHS)

# FAST mode, figures and study results in fresh temporary directories (one pair per pytest call)
PYTEST := ENDOLAB_FAST=1 ENDOLAB_FIGURES_DIR=$$(mktemp -d) ENDOLAB_STUDIES_DIR=$$(mktemp -d) $(PY) -m pytest

# Stage 2 runs on two processes, a test file (or notebook) per process at a time: on two cores that is
# about 30 % less wall time; stage 1 is quicker in one process (a worker's start-up is most of its time).
test: $(STAMP)  ## the whole suite (FAST mode): stage 1 = test-fast, then stage 2 = the slow tests and the notebooks
	$(PYTEST) tests -m "not slow" -q
	$(PYTEST) tests -m slow --nbmake notebooks -q -n 2 --dist loadfile

test-fast: $(STAMP)  ## stage 1 only: every test not marked slow, the loop to run while developing
	$(PYTEST) tests -m "not slow" -q

# Notebooks 00 and 03 (FAST mode) in JupyterLab in headless Chromium, through the UI: Run All Cells, no
# error, a slider moved, each interactive 3-D scene turned (tests/browser). Screenshots go to a temporary
# folder; a failure prints their paths, the browser console and the server log. SIGINT at 300 s lets
# pytest stop the server on the way out.
test-browser: $(STAMP) $(CHROMIUM)  ## notebooks 00 and 03 run in JupyterLab in headless Chromium: no error, a slider moved, 3-D turned (~40 s)
	timeout --signal=INT --kill-after=30 300 env $(PYTEST) tests/browser -v -s

$(CHROMIUM):
	@echo "$(CHROMIUM) is missing: installing Debian's chromium package"
	@{ $(if $(filter 0,$(shell id -u)),,sudo -n) sh -c 'apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium'; } \
	  || { echo "make test-browser: could not install Debian's chromium (the reason is above); install it (apt-get install chromium, as root) and run again"; exit 1; }
	@test -x $@ || { echo "make test-browser: the chromium package did not install $@"; exit 1; }

# The fuzz targets (pytest -m fuzz) run a few hundred cases each in make test; here many more, derandomized
# like there. ENDOLAB_FUZZ_EXAMPLES=N make fuzz sets the cases per target.
fuzz: $(STAMP)  ## the hypothesis fuzz targets with 10 000 cases each (ENDOLAB_FUZZ_EXAMPLES to change), with statistics
	ENDOLAB_FUZZ_EXAMPLES=$${ENDOLAB_FUZZ_EXAMPLES:-10000} $(PYTEST) tests -m fuzz -q --hypothesis-show-statistics

test-opencv4:  ## the suite (without notebooks) against OpenCV 4.x in .venv-cv4, as peers still run it
	$(PYTHON) -m venv .venv-cv4
	.venv-cv4/bin/python -m pip install --quiet --upgrade pip
	.venv-cv4/bin/python -m pip install --quiet -e '.[test]' 'opencv-python-headless<5'
	ENDOLAB_FAST=1 ENDOLAB_FIGURES_DIR=$$(mktemp -d) ENDOLAB_STUDIES_DIR=$$(mktemp -d) .venv-cv4/bin/python -m pytest tests -q

reproduce: $(STAMP)  ## execute every notebook headless (full mode), writing figures/ (studies run afresh in a temp store)
	ENDOLAB_STUDIES_DIR=$${ENDOLAB_STUDIES_DIR:-$$(mktemp -d)} $(PY) -m endolab.reproduce $(NOTEBOOKS)

lab: $(STAMP)  ## JupyterLab on notebooks/, on 127.0.0.1 (inline figures; --allow-root when run as root)
	env -u MPLBACKEND -u PYVISTA_OFF_SCREEN $(VENV)/bin/jupyter lab --ServerApp.ip=127.0.0.1 $(ALLOW_ROOT) notebooks

bench: $(STAMP)  ## benchmarks, side by side with OpenCV where it applies
	$(PY) -m benchmarks

clean:  ## remove the virtual environment and caches
	rm -rf $(VENV) .venv-cv4 .pytest_cache .hypothesis
