# evocad: `make demo` and `make test` work on a fresh machine with only python3 and make.
# demo: builds and simulates the bundled models/sine_grid.toml into out/ (plus primitives and coupons).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.evocad-installed
OUT    ?= out

.PHONY: all venv demo test test-fast fuzz bench bench-quick clean distclean

all: test

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,render,fast]'
	@touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/python -m evocad demo -o $(OUT)

# the suite runs on every core (pytest-xdist, a test file per worker so its module fixtures are built once);
# TEST_ARGS="-n 0" runs it in one process
TEST_ARGS ?= -n auto --dist loadfile
test: $(STAMP)
	$(BIN)/python -m pytest -q $(TEST_ARGS)

fuzz: $(STAMP)
	$(BIN)/python -m pytest -q tests/fuzz

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q $(TEST_ARGS) -m "not slow"

# bench: every benchmark at 10x10, 20x20, 30x30 (build) and 10x10, 20x20, 40x40 (simulate), one table;
# BENCH_ARGS="--compare 47c7922" also measures that revision in the same run and prints the ratios
bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py $(BENCH_ARGS)

bench-quick: $(STAMP)
	$(BIN)/python benchmarks/run_all.py --quick $(BENCH_ARGS)

clean:
	rm -rf $(OUT) .pytest_cache build dist
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
