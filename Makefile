# The two commands of the README: `make demo` (set up + main job) and `make test`.
# Everything installs into .venv in this folder; torch is pinned through constraints.txt
# (the CPU build 2.13.0; any other spec pulls a multi-GB CUDA build here).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/pip install --disable-pip-version-check -q -c constraints.txt
TASK ?= ball

.PHONY: install install-test demo test bench reproduce reproduce-quick clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.core: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP) -e '.[dev]'
	touch $@

$(VENV)/.test: $(VENV)/.core pyproject.toml
	$(PIP) -e '.[dev,loaders]'
	touch $@

install: $(VENV)/.core

install-test: $(VENV)/.test

## set up, then the main job on the default task: generate -> inspect -> preview -> fit -> evaluate -> report
demo: install
	@start=$$(date +%s); set -e; \
	$(BIN)/ndiv-data generate $(TASK); \
	$(BIN)/ndiv-data info data/$(TASK)/sparse.h5; \
	$(BIN)/ndiv-data validate data/$(TASK)/dense.h5; \
	$(BIN)/ndiv-data preview data/$(TASK)/dense.h5 --out data/$(TASK)/preview.png; \
	$(BIN)/python scripts/reproduce.py --quick; \
	echo "main job done in $$(( $$(date +%s) - start )) s: data in data/$(TASK)/, runs and report in runs/reproduce-quick/ (report/table1.md, fig2_$(TASK).png)"

## Table 1 and Figures 2-3: every task x {vae, gan, ndiv} x 3 seeds and ball ndiv+codes, under 3 h here (docs/results.md says what it took)
reproduce: install
	$(BIN)/python scripts/reproduce.py

reproduce-quick: install
	$(BIN)/python scripts/reproduce.py --quick

## the test suite (installs the optional loader frameworks it exercises)
test: install-test
	$(BIN)/python -m pytest -q

## speed claims, measured side by side (not part of the tests)
bench: install
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) data runs report
