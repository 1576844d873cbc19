# ntrailer_sym: common tasks.  Defaults: N=4 trailers, Q=6 ellipses, M=5 segments, MDT=exact.
#
# Everything runs in the project's own virtual environment .venv/ (ignored by git): `make setup`
# (and `make demo`) create it with $(BOOTSTRAP_PYTHON) and install the project into it; every other
# target uses $(PYTHON) = .venv/bin/python and sets the environment up first if it is missing or older
# than pyproject.toml.  To use another environment instead: make test PYTHON=/path/to/python
# (then nothing is created or installed).
BOOTSTRAP_PYTHON ?= python3
VENV ?= .venv
PYTHON ?= $(VENV)/bin/python
EXTRAS ?= dev,dask,parquet
N ?= 4
Q ?= 6
M ?= 5
MDT ?= exact
CHECK_Q ?= 1
CHECK_M ?= 1
SCENARIO ?= scenarios/scenario1.toml
SEEDS ?= 3
NTRAILER ?= $(PYTHON) -m ntrailer_sym.cli

VENV_STAMP := $(VENV)/.ntrailer-installed
# targets that run Python depend on the venv only while PYTHON is the venv's own python
ENV_READY := $(if $(filter $(VENV)/bin/python,$(PYTHON)),$(VENV_STAMP))

.PHONY: setup demo gen gen-all test test-slow mutation-check check lint bench scenarios fields moving moving-animate trains clean

$(VENV_STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(BOOTSTRAP_PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --upgrade pip
	$(VENV)/bin/python -m pip install -e '.[$(EXTRAS)]'
	touch $@

setup:            ## create .venv/ and install the project with its test tools (editable)
	rm -f $(VENV_STAMP)
	$(MAKE) --no-print-directory $(VENV_STAMP)

demo: setup       ## set up and run the bundled Scenario 1 with figures into out/demo
	$(NTRAILER) run $(SCENARIO) --out out/demo --plot

gen: $(ENV_READY)  ## generate kernels into generated/: make gen N=12 [Q=6 M=5 MDT=exact]
	$(NTRAILER) gen --n $(N) --q $(Q) --m $(M) --mdt $(MDT)

gen-all: $(ENV_READY)  ## regenerate every committed module in generated/
	$(PYTHON) -m ntrailer_sym.regenerate

test: $(ENV_READY)  ## the default test suite (what CI runs): .venv/bin/python -m pytest -q -n 2
	$(PYTHON) -m pytest -q -n 2

test-slow: $(ENV_READY)  ## full scenario runs and other long tests
	$(PYTHON) -m pytest -q -m slow

mutation-check: $(ENV_READY)  ## three model mutations, each must fail a default-suite test (minutes; not in CI)
	PYTHON=$(PYTHON) tests/mutation_check.sh

check: $(ENV_READY)  ## derivation check at random states: make check N=2 [CHECK_Q=1 CHECK_M=1]
	$(NTRAILER) check --n $(N) --q $(CHECK_Q) --m $(CHECK_M) --mdt $(MDT)

lint: $(ENV_READY)
	$(PYTHON) -m ruff check ntrailer_sym tests bench

bench: $(ENV_READY)  ## benchmarks -> BENCHMARKS.md (about 30 minutes; needs the bench extra for JAX/CasADi)
	$(PYTHON) bench/run_all.py
	$(PYTHON) bench/sweep_bench.py
	$(PYTHON) bench/tune_bench.py
	$(PYTHON) bench/compile_bench.py
	$(PYTHON) bench/compile_bench.py --shape 12,6,5 --only before,current

scenarios: $(ENV_READY)  ## the paper's three scenarios with figures and a summary table
	$(PYTHON) -m ntrailer_sym.reproduce

moving: $(ENV_READY)  ## the bundled moving-obstacle scenarios, verified, with figures (docs/moving_obstacles.md)
	$(PYTHON) -m ntrailer_sym.moving_run

moving-animate: $(ENV_READY)  ## the same, with an animation per scenario
	$(PYTHON) -m ntrailer_sym.moving_run --animate

trains: $(ENV_READY)  ## the bundled several-trains scenarios, verified, with figures (docs/trains.md)
	$(PYTHON) -m ntrailer_sym.multi_run

fields: $(ENV_READY)  ## escape benchmark on random scenes -> out/fields (SEEDS=3 per family, level and n)
	$(NTRAILER) fields --out out/fields --seeds $(SEEDS)

clean:            ## remove outputs and caches (not .venv/: rm -rf .venv for that)
	rm -rf out .pytest_cache build
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +
