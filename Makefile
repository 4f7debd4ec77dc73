# gtg-data: two commands on a fresh machine.
#   make demo   build a relabelled graph store from the embedded synthetic default, train, predict, evaluate
#   make test   lint (ruff) and run the test suite: what CI runs (.ci/run)
#   make bench  run every benchmark, JSON figures in out/bench/, one summary table
#   make s3-demo the demo recipe on a local S3 API + a 2-worker dask cluster: run, info, verify, train, relabel
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.gtg-installed
DEMO_OUT ?= out/demo

.PHONY: demo test lint bench install clean s3-demo

$(STAMP): pyproject.toml scripts/setup_env.sh
	PYTHON=$(PYTHON) VENV=$(VENV) bash scripts/setup_env.sh
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/gtg-data demo --out $(DEMO_OUT)

s3-demo: $(STAMP)
	VENV=$(VENV) bash scripts/s3_flow.sh

test: $(STAMP) lint
	$(PY) -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check .

BENCH_OUT ?= out/bench

bench: $(STAMP)
	mkdir -p $(BENCH_OUT)
	for b in benchmarks/bench_*.py; do n=$$(basename $$b .py); $(PY) $$b --json $(BENCH_OUT)/$${n#bench_}.json || exit 1; done
	$(PY) benchmarks/summary.py $(BENCH_OUT)

clean:
	rm -rf out .pytest_cache
