# The two commands of the README:
#   make demo   creates .venv, installs the project, runs the main job (writes out/)
#   make test   same venv, runs the whole test suite
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench catalog urdf lint docs clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test,fast]"
	$(BIN)/python -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/pidpbc demo --out out/

test: $(STAMP)
	$(BIN)/python -m pytest --durations=15

bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,fast,bench]"
	for f in benchmarks/bench_*.py; do $(BIN)/python $$f || exit 1; done

catalog: $(STAMP)
	$(BIN)/python scripts/make_catalog.py

urdf: $(STAMP)
	$(BIN)/python -m pidpbc_pin.models

# ruff (lint, then formatting) and mypy with the settings of pyproject.toml
LINT_PATHS := pidpbc_pin tests benchmarks scripts examples
lint: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,fast,dev]"
	$(BIN)/ruff check $(LINT_PATHS)
	$(BIN)/ruff format --check $(LINT_PATHS)
	$(BIN)/mypy

# The HTML documentation, warnings as errors. The notebooks are executed during the build;
# DOCS_EXECUTE=off renders them without running them (the test suite executes them anyway);
# with PIDPBC_EXECUTED_NOTEBOOKS set (CI), the notebooks the tests executed are shown as run.
# -E: a fresh build each time, so that warnings of unchanged pages are not hidden.
DOCS_EXECUTE ?= force
docs: $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,fast,docs]"
	PIDPBC_DOCS_EXECUTE=$(DOCS_EXECUTE) $(BIN)/sphinx-build -E -W --keep-going -q -b html docs docs/_build/html

clean:
	rm -rf $(VENV) out build *.egg-info docs/_build docs/notebooks
