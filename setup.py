"""The optional C extensions; everything else is in pyproject.toml.

* ``rotorfusion._engine``: the generated C filter step (``csrc/rotorfusion.c``, made from the
  Python kernel by ``tools/gen_c.py``) in float64 and float32 builds, each generic and
  specialised for the presets' switches (``-DRF_SPEC``): the engine of ``fuse``, sensor stacks
  and ``RotorFilter.update``.
* ``rotorfusion._fastupdate``: the per-call plumbing of ``RotorFilter.update``.

``optional=True``: without a C compiler the build goes on without them, and the package runs
its numba kernels instead (the same results, one warning).
"""

import numpy
from setuptools import Extension, setup

# -ffp-contract=off: no fused multiply-add, so that the C step rounds like the Python oracle
# (and the float build like the microcontroller's). -fno-math-errno: sqrt is one instruction.
C_FLAGS = ["-O2", "-ffp-contract=off", "-fno-math-errno"]

setup(ext_modules=[
    Extension("rotorfusion._engine",
              ["src/rotorfusion/_engine.c", "src/rotorfusion/_engine64.c",
               "src/rotorfusion/_engine32.c",
               *[f"src/rotorfusion/_engine{bits}_{preset}.c" for bits in (64, 32)
                 for preset in ("default", "paper", "offline")]],
              include_dirs=[numpy.get_include(), "csrc"], extra_compile_args=C_FLAGS,
              depends=["csrc/rotorfusion.c", "csrc/rotorfusion.h",
                       "src/rotorfusion/_engine_loops.h"], optional=True),
    Extension("rotorfusion._fastupdate", ["src/rotorfusion/_fastupdate.c"],
              include_dirs=[numpy.get_include()], optional=True),
])
