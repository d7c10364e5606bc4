# rotorfusion: two commands set everything up on a fresh machine.
#   make demo   creates .venv, installs, runs the main job on the bundled recording
#   make test   creates .venv, installs (with the bench extra: the peer filters vqf, imufusion
#               and ahrs, so that the comparisons with them run; and the jit extra, numba, so that
#               the C engine is tested against numba's builds), runs ruff, mypy and every test
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-dev
BENCH_STAMP := $(VENV)/.installed-bench

.PHONY: test demo lint bench reproduce install clean clean-cache csrc mcu mcu-fixed

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml setup.py src/rotorfusion/_fastupdate.c src/rotorfusion/_engine*.[ch] \
		csrc/rotorfusion.c csrc/rotorfusion.h | $(BIN)/python
	$(BIN)/python -m pip install --quiet -e ".[dev,jit,plot,data,parquet,batch]"
	touch $(STAMP)

$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[dev,jit,plot,data,parquet,batch,bench]"
	touch $(BENCH_STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(BIN)/ruff check .

test: $(BENCH_STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q

# the C library (csrc/) from the Python kernel: run after every edit of filters/kernel.py (or of
# a kernel it calls), then commit csrc/; tests/test_cgen.py fails while csrc/ is stale
csrc: $(BIN)/python
	$(BIN)/python tools/gen_c.py

# the generated C on an emulated Cortex-M4F beside Fusion and vqf (needs gcc-arm-none-eabi,
# libnewlib-arm-none-eabi, qemu-system-arm): writes benchmarks/results/mcu.md
mcu: $(STAMP)
	$(BIN)/python -m pip install --quiet vqf
	$(BIN)/python tools/mcu.py

# the fixed-point paper preset (csrc/fixed/) against float64 on BROAD, and on an emulated
# Cortex-M3 (mps2-an385) and M0 (microbit): writes benchmarks/results/mcu_fixed.md
mcu-fixed: $(STAMP)
	$(BIN)/python tools/mcu_fixed.py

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
	rm -rf $(VENV) build/mcu .pytest_cache .ruff_cache .mypy_cache build dist src/*.egg-info
