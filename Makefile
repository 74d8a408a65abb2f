# Two entry points for a fresh machine (each creates its own virtual environment):
#   make demo   install navsofe and run the shipped demo scenario (results + plots in out/demo)
#   make test   install navsofe with its test dependencies and run the whole test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test lint bench clean

$(BIN)/activate: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	touch $(BIN)/activate

demo: $(BIN)/activate
	mkdir -p out/demo
	$(BIN)/navsofe run demo --mode covariance --out out/demo/demo-covariance.nc --plots out/demo/covariance --no-progress
	$(BIN)/navsofe run demo --mode montecarlo --runs 500 --out out/demo/demo-montecarlo.nc --plots out/demo/montecarlo --no-progress
	$(BIN)/navsofe info out/demo/demo-montecarlo.nc

test: $(BIN)/activate
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/python -m pytest

lint: $(BIN)/activate
	$(BIN)/ruff check src tests benchmarks

bench: $(BIN)/activate
	$(BIN)/python benchmarks/covariance_115.py

clean:
	rm -rf $(VENV) out
