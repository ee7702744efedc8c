# Every target creates the virtual environment on first use and installs the
# package with the pinned versions of constraints.txt.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv install test demo lint format bench latency clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[all,dev]"
	touch $(STAMP)

venv install: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/python -m multiarm_sca.demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks examples
	$(BIN)/ruff format --check src tests benchmarks examples
	$(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff format src tests benchmarks examples
	$(BIN)/ruff check --fix src tests benchmarks examples

# The comparison tables of benchmarks/ at their quick sizes (minutes); the full runs and their
# commands are in docs/results.md. BENCH_ARGS="" runs them at full size.
BENCH_ARGS ?= --quick
bench: $(STAMP)
	$(BIN)/python benchmarks/labelling.py $(BENCH_ARGS)
	$(BIN)/python benchmarks/runtime.py $(BENCH_ARGS)
	$(BIN)/python benchmarks/modulation.py $(BENCH_ARGS)

latency: $(STAMP)
	$(BIN)/python -m pytest -q -m latency -s

clean:
	rm -rf $(VENV) build *.egg-info
