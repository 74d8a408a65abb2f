# Two entry points for a fresh machine (each creates its own virtual environment):
#   make demo   install navsofe and run the shipped demo scenario (results + plots in out/demo)
#   make test   install navsofe with its test dependencies and run the whole test suite, then the
#               NumPy-fallback leg (make test-nonumba)
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin

.PHONY: demo test test-nonumba lint bench docs clean

# The NumPy fallback of every compiled kernel (NAVSOFE_NO_NUMBA=1): the engine's tests (Bierman,
# U-D factors, the event loop that replaces the compiled covariance analysis), Monte Carlo runs
# (batched and masked Bierman updates, over two worker processes) and an INS filter.
NONUMBA_TESTS := tests/estimation \
	tests/runner/test_montecarlo_runs.py::test_same_numbers_with_one_and_two_workers_and_any_block_grouping \
	tests/runner/test_montecarlo_runs.py::test_monitoring_rejects_a_100_sigma_outlier_and_stays_consistent \
	tests/ins/test_loosely_coupled_synthetic.py::test_lc_recovers_injected_biases_and_innovations_consistent

$(BIN)/activate: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e ".[test]"
	$(BIN)/navsofe compile  # numba kernels into numba's cache now, not at the first run
	touch $(BIN)/activate

demo: $(BIN)/activate
	mkdir -p out/demo
	$(BIN)/navsofe run demo --mode covariance --out out/demo/demo-covariance.nc --plots out/demo/covariance --no-progress
	$(BIN)/navsofe run demo --mode montecarlo --runs 500 --out out/demo/demo-montecarlo.nc --plots out/demo/montecarlo --no-progress
	$(BIN)/navsofe info out/demo/demo-montecarlo.nc

test: $(BIN)/activate
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/python -m pytest
	$(MAKE) --no-print-directory test-nonumba

test-nonumba: $(BIN)/activate
	NAVSOFE_NO_NUMBA=1 $(BIN)/python -m pytest $(NONUMBA_TESTS)

# The API reference (docs/api.md): pdoc over the public names, offline, into out/api (not committed).
docs: $(BIN)/activate
	$(BIN)/python docs/api.py out/api

lint: $(BIN)/activate
	$(BIN)/ruff check src tests benchmarks

bench: $(BIN)/activate
	$(BIN)/python benchmarks/covariance_115.py

clean:
	rm -rf $(VENV) out
