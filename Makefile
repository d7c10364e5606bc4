# rotorfusion: two commands set everything up on a fresh machine.
#   make demo   creates .venv, installs, runs the main job on the bundled recording
#   make test   creates .venv, installs (with the bench extra: the peer filters vqf, imufusion
#               and ahrs, so that the comparisons with them run), runs ruff, mypy and every test
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev
BENCH_STAMP := $(VENV)/.installed-bench

.PHONY: test demo lint bench reproduce install clean clean-cache

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml setup.py src/rotorfusion/_fastupdate.c | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[dev,plot,data]"
	touch $(STAMP)

$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[dev,plot,data,bench]"
	touch $(BENCH_STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(BENCH_STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

demo: $(STAMP)
	$(BIN)/python examples/demo.py

bench: $(BENCH_STAMP)
	$(BIN)/python benchmarks/speed.py
	$(BIN)/python benchmarks/broad.py

reproduce: $(STAMP)
	$(BIN)/rotorfusion reproduce --out reproduction

# numba's on-disk cache tracks each kernel's own file only: after editing a kernel that another
# file's kernel calls (e.g. vectors/dcm.py, used by filters/kernel.py), drop the cache.
clean-cache:
	find src -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache build dist src/*.egg-info
