# Quick start: `make demo` (install, run both paper scenarios, write plots) and `make test`.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint install clean bench report

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/wipmpc run navigation-sine --out out/navigation-sine
	$(BIN)/wipmpc run helix --out out/helix
	@echo "Plots, summary.json and time series are in out/navigation-sine/ and out/helix/"

test: $(STAMP)
	$(BIN)/ruff check wipmpc tests benchmarks examples
	$(BIN)/ruff format --check wipmpc tests benchmarks examples
	$(BIN)/mypy wipmpc
	$(BIN)/python -m pytest -q

lint: $(STAMP)
	$(BIN)/ruff check --fix wipmpc tests benchmarks examples
	$(BIN)/ruff format wipmpc tests benchmarks examples

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
