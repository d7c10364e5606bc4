"""The optional C extension of RotorFilter.update's fast path; everything else is in pyproject.toml.

``optional=True``: without a C compiler the build goes on without it, and ``update`` takes its
pure numba path (the same results, slower per call).
"""

import numpy
from setuptools import Extension, setup

setup(ext_modules=[Extension("rotorfusion._fastupdate", ["src/rotorfusion/_fastupdate.c"],
                             include_dirs=[numpy.get_include()], optional=True)])
