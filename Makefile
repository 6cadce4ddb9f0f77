# moderl_ocp — two commands: `make demo` and `make test`.
# The virtual environment is reused while it is current: it is (re)installed only
# when it is missing, when pyproject.toml changed, or when the package no longer imports.

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_ARGS ?=

.PHONY: demo test venv lint bench clean-venv models

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)
	@$(BIN)/python -c "import moderl_ocp" 2>/dev/null || { rm -f $(STAMP); $(MAKE) $(STAMP); }

demo: venv
	$(BIN)/moderl-ocp demo $(DEMO_ARGS)

test: venv
	$(BIN)/python -m pytest -q -n 2 --durations=15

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
