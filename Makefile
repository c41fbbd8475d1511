# Set-up and everyday commands. `make demo` and `make test` create .venv when missing.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-dev
BENCH_STAMP := $(VENV)/.installed-bench
DOCS_STAMP := $(VENV)/.installed-docs
export MPLBACKEND := Agg
# One intra-op thread: on 2-core machines small torch ops were ~10x slower with 2 (see docs).
export OMP_NUM_THREADS ?= 1

.PHONY: venv demo test test-fast lint bench docs clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev,learn,envs,cluster]"
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/octool expert --plant quad --plot out/demo/quad_circle.png --out out/demo

test: $(STAMP)
	$(PY) -m pytest -n 2 --durations=15

test-fast: $(STAMP)
	$(PY) -m pytest -n 2 -m "not slow"

lint: $(STAMP)
	$(VENV)/bin/ruff check .

$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev,learn,envs,cluster,bench]"
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(PY) bench/lowering.py
	$(PY) bench/expert.py
	$(PY) bench/mppi.py
	$(PY) bench/pinet.py --iterations 1 10 50 --naive --threads 1 2
	$(PY) bench/pinet_plan.py --repeats 2
	$(PY) bench/envs.py

# The API reference and the gallery need every optional module: torch (learn), gymnasium (envs).
$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -c constraints.txt -e ".[dev,docs,learn,envs,cluster]"
	touch $(DOCS_STAMP)

# HTML site in docs/_build/html; runs every example (sphinx-gallery); any warning fails.
docs: $(DOCS_STAMP)
	$(PY) -m sphinx -W --keep-going -b html docs docs/_build/html

clean:
	rm -rf $(VENV) out .pytest_cache docs/_build docs/auto_examples docs/api/generated
