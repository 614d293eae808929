# Two commands do all the set-up: `make demo` and `make test` (each creates .venv if needed).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup tools demo test bench lint clean clean-cache firmware-host

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e '.[dev]'
	$(BIN)/rig compile
	touch $(STAMP)

# Debian's HDF5 1.10 command-line tools, to prove session files open outside h5py (tests/test_file_compat.py),
# the compilers the benchmarks' compiled peer builds with (numbalsoda: the bench extra), and the C compiler of
# the sensor board firmware's host build (tests/test_firmware.py), and headless Chromium with its driver for the
# browser test of --viewer serve (tests/test_viewer_serve.py); installed when this is a Debian machine and we
# may (root), otherwise those tests are skipped
tools: setup
	@command -v h5dump >/dev/null && command -v gfortran >/dev/null && command -v cmake >/dev/null \
	  && command -v cc >/dev/null && command -v chromium >/dev/null && command -v chromedriver >/dev/null \
	  || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null \
	  && apt-get update -qq && apt-get install -y -qq hdf5-tools gfortran cmake gcc chromium chromium-driver; } \
	  || echo "note: h5dump/gfortran/cmake/gcc/chromium not installed (apt-get install hdf5-tools gfortran cmake gcc chromium chromium-driver): some tests are skipped"
	@$(BIN)/python -c "import numbalsoda" 2>/dev/null || { command -v gfortran >/dev/null \
	  && $(BIN)/pip install -q -e '.[dev,bench]'; } \
	  || echo "note: numbalsoda not installed: the compiled-peer benchmark and its tests are skipped"
	@$(BIN)/python -c "import distributed" 2>/dev/null || $(BIN)/pip install -q -e '.[dev,dask]' \
	  || echo "note: dask[distributed] not installed: the Dask campaign test is skipped"

# the sensor board's firmware built for this machine (stdin/stdout for the serial link): build/board-host
firmware-host:
	mkdir -p build
	cc -std=c99 -O2 -Wall -Wextra -Werror -o build/board-host firmware/src/protocol.c firmware/src/app.c \
	  firmware/host/hal_host.c

demo: setup
	$(BIN)/rig run --out demo

test: setup tools
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

bench: setup tools
	$(BIN)/rig bench --json docs/benchmarks.json --markdown docs/benchmarks.md

lint: setup
	$(BIN)/ruff check .

clean: clean-cache
	rm -rf $(VENV) demo .pytest_cache

# numba's compiled kernels: a directory per hash of the sources (controller/kernel_cache.py), and
# what older trees left next to the sources
clean-cache:
	rm -rf "$${XDG_CACHE_HOME:-$$HOME/.cache}/rig-service/numba"
	find . -path ./.venv -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -print -exec rm -f {} +
