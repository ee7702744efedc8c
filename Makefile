# Every target creates the virtual environment on first use and installs the
# package with the pinned versions of constraints.txt.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
NATIVE_STAMP := $(VENV)/.native
NATIVE_SRC := $(wildcard cpp/CMakeLists.txt cpp/pyproject.toml cpp/cmake/*.cmake cpp/include/multiarm_sca/*.hpp cpp/python/*.cpp)

.PHONY: venv install test demo lint format bench latency browser docs clean

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e ".[all,dev]"
	touch $(STAMP)

# the compiled evaluator (cpp/, optional): if it does not build, the numpy path is used
$(NATIVE_STAMP): $(STAMP) $(NATIVE_SRC) constraints.txt
	$(BIN)/python -m pip install --quiet -c constraints.txt scikit-build-core nanobind cmeel-eigen
	$(BIN)/python -m pip install --quiet --no-build-isolation ./cpp \
		|| echo "note: the compiled evaluator (cpp/) did not build; the numpy path is used"
	touch $(NATIVE_STAMP)

venv install: $(STAMP) $(NATIVE_STAMP)

test: $(STAMP) $(NATIVE_STAMP)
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

# the browser of the viewer's screenshots and browser test (Debian's chromium; playwright's own
# browser downloads are not used)
browser:
	command -v chromium >/dev/null || (apt-get update && apt-get install -y chromium)

# the pages of docs/ and the API reference generated from the docstrings, into docs/_build/html
# (Sphinx; a warning, an unresolved reference among them, fails the build)
docs: $(STAMP)
	$(BIN)/python -m sphinx -b html -W --keep-going -n -q docs docs/_build/html

latency: $(STAMP)
	$(BIN)/python -m pytest -q -m latency -s

clean:
	rm -rf $(VENV) build *.egg-info
