# Two commands do all the set-up: `make demo` and `make test` (each creates .venv if needed).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test bench lint clean clean-cache

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e '.[dev]'
	touch $(STAMP)

demo: setup
	$(BIN)/rig run --out demo

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/rig bench --json bench/results.json --markdown docs/benchmarks.md

lint: setup
	$(BIN)/ruff check .

clean: clean-cache
	rm -rf $(VENV) demo .pytest_cache

# numba's on-disk cache does not notice changes in modules a cached kernel calls into
clean-cache:
	find . -path ./.venv -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -print -exec rm -f {} +
