# ntrailer_sym: common tasks.  Defaults: N=4 trailers, Q=6 ellipses, M=5 segments, MDT=exact.
PYTHON ?= python3
N ?= 4
Q ?= 6
M ?= 5
MDT ?= exact
CHECK_Q ?= 1
CHECK_M ?= 1
SCENARIO ?= scenarios/scenario1.toml
NTRAILER ?= $(PYTHON) -m ntrailer_sym.cli

.PHONY: setup demo gen gen-all test test-slow check lint bench scenarios moving moving-animate trains clean

setup:            ## install the project and its test tools (editable)
	$(PYTHON) -m pip install -e '.[dev,dask,parquet]'

demo: setup       ## set up and run the bundled Scenario 1 with figures into out/demo
	$(NTRAILER) run $(SCENARIO) --out out/demo --plot

gen:              ## generate kernels: make gen N=12 [Q=6 M=5 MDT=exact]
	$(NTRAILER) gen --n $(N) --q $(Q) --m $(M) --mdt $(MDT)

gen-all:          ## regenerate every committed module in generated/
	$(PYTHON) -m ntrailer_sym.regenerate

test:             ## the default test suite (what CI runs)
	$(PYTHON) -m pytest -q

test-slow:        ## full scenario runs and other long tests
	$(PYTHON) -m pytest -q -m slow

check:            ## derivation check at random states: make check N=2 [CHECK_Q=1 CHECK_M=1]
	$(NTRAILER) check --n $(N) --q $(CHECK_Q) --m $(CHECK_M) --mdt $(MDT)

lint:
	$(PYTHON) -m ruff check ntrailer_sym tests bench

bench:            ## benchmarks -> BENCHMARKS.md (about 20 minutes; needs the bench extra for JAX/CasADi)
	$(PYTHON) bench/run_all.py
	$(PYTHON) bench/sweep_bench.py

scenarios:        ## the paper's three scenarios with figures and a summary table
	$(PYTHON) -m ntrailer_sym.reproduce

moving:           ## the bundled moving-obstacle scenarios, verified, with figures (docs/moving_obstacles.md)
	$(PYTHON) -m ntrailer_sym.moving_run

moving-animate:   ## the same, with an animation per scenario
	$(PYTHON) -m ntrailer_sym.moving_run --animate

trains:           ## the bundled several-trains scenarios, verified, with figures (docs/trains.md)
	$(PYTHON) -m ntrailer_sym.multi_run

clean:
	rm -rf out .pytest_cache
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
