# Front door: `make demo` runs the main demo, `make test` runs the tests.
# Both create .venv/ on first use (idempotent; re-installs only when pyproject.toml changes).

PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Single-host runs: DDS over shared memory only (see README, "Networking").
export FASTDDS_BUILTIN_TRANSPORTS ?= SHM
export MPLBACKEND ?= Agg
# Many tiny linear-algebra problems: one BLAS thread per process (threaded OpenBLAS made
# single solves up to 100x slower on a loaded 2-core machine).
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: venv demo test test-fast lint bench mutation clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade "pip>=24"
	$(PY) -m pip install --quiet -e ".[ros,sim,perception,eval,fast,dev]"
	# compile the optional numba kernels once into their on-disk cache (about a minute of
	# CPU), so that no test, node or demo process pays for it
	$(PY) -m emp_core.compiled
	touch $(STAMP)

demo: venv
	$(PY) -m emp_ros.demo --out demo_output

test: venv
	$(PY) -m pytest -q

test-fast: venv
	$(PY) -m pytest -q -m "not ros"

lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

bench: venv
	$(PY) -m benchmarks.lasa_table1 --quick

# Mutation testing of the safety-critical modules (mutants in tools/mutants.yaml): one test
# run at a time, at low priority; writes benchmarks/results/mutation.json. Not in `make test`.
mutation: venv
	nice -n 10 $(PY) tools/mutants.py

clean:
	rm -rf $(VENV) demo_output .pytest_cache
