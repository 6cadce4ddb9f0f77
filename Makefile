# moderl_ocp — `make demo`, `make test` and `make docs`, each one command from a clean clone.
# They install everything (`.[all,dev,docs]`: the core, every extra, the test and docs tools)
# into .venv. The virtual environment is reused while it is current: it is (re)installed only
# when it is missing, when pyproject.toml changed, or when the package no longer imports.
# A light install for users who only solve and run MPC: `pip install moderl_ocp` (the core).

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_ARGS ?=

.PHONY: demo test test-all docs venv lint bench clean-venv clean-docs models

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[all,dev,docs]'
	@touch $(STAMP)

venv: $(STAMP)
	@$(BIN)/python -c "import moderl_ocp" 2>/dev/null || { rm -f $(STAMP); $(MAKE) $(STAMP); }

demo: venv
	$(BIN)/moderl-ocp demo $(DEMO_ARGS)

# make test: the suite without the tests marked slow; make test-all: every test (CI runs it)
test: venv
	$(BIN)/python -m pytest -q -n 2 --durations=15 -m "not core_only and not slow"

test-all: venv
	$(BIN)/python -m pytest -q -n 2 --durations=15 -m "not core_only"

# the API reference, the user guide (docs/*.md) and the executed tutorial; warnings are errors
docs: venv
	MPLBACKEND=Agg $(BIN)/python -m sphinx -W --keep-going -q -b html docs docs/_build/html
	@echo "docs/_build/html/index.html"

clean-docs:
	rm -rf docs/_build docs/tutorial_gallery

lint: venv
	$(BIN)/ruff check moderl_ocp tests benchmarks examples
	$(BIN)/ruff format --check moderl_ocp tests benchmarks examples

bench: venv
	$(BIN)/python benchmarks/train_dynamics.py
	$(BIN)/python benchmarks/export.py
	$(BIN)/python benchmarks/ocp.py

models: venv
	$(BIN)/python models/make_models.py

clean-venv:
	rm -rf $(VENV)
