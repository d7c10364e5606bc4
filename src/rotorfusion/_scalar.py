"""Scalar building blocks of every kernel, each equation written once.

These functions take and return plain scalars (or tuples of them). Compiled with numba they are
inlined into the filter step; through :func:`rotorfusion._jit.rebuild` the same code runs on
numpy arrays (the broadcasting functions of :mod:`rotorfusion.quaternion`) and on counting
numbers (the operation counts of the paper's tables).

Numeric constants are module-level names listed in :data:`CONSTANTS`, so that
:func:`rotorfusion._jit.specialize` can rebuild a kernel in single precision.
"""

from __future__ import annotations

import struct

import numpy as np

from ._jit import intrinsic, kernel

ZERO = 0.0
HALF = 0.5
ONE = 1.0
ONE_HALF = 1.5
TWO = 2.0
SIXTH = 1.0 / 6.0
# Walczyk & Moroz (2021), "InvSqrt11": one modified Newton step after the magic 0x5F1FFFF9
MOROZ_K1 = 0.703952253
MOROZ_K2 = 2.38924456

CONSTANTS = {
    "ZERO": ZERO, "HALF": HALF, "ONE": ONE, "ONE_HALF": ONE_HALF, "TWO": TWO, "SIXTH": SIXTH,
    "MOROZ_K1": MOROZ_K1, "MOROZ_K2": MOROZ_K2,
}

#: Inverse square root methods, as stored in the kernel coefficients.
ISQRT_EXACT = 0
ISQRT_QUAKE = 1
ISQRT_MOROZ = 2
ISQRT_METHODS = {"exact": ISQRT_EXACT, "quake": ISQRT_QUAKE, "moroz": ISQRT_MOROZ}

#: The float32 normal range: the bit-level inverse square roots only work inside it.
F32_MIN = 1.1754944e-38
F32_MAX = 3.4028235e38

QUAKE_MAGIC = 0x5F3759DF
MOROZ_MAGIC = 0x5F1FFFF9


def _f32_bits_py(x):  # type: ignore[no-untyped-def]
    if isinstance(x, np.ndarray):
        return np.asarray(x, dtype=np.float32).view(np.int32)
    return np.int32(struct.unpack("<i", struct.pack("<f", float(x)))[0])


def _bits_f32_py(i):  # type: ignore[no-untyped-def]
    # widened to float64 like numba widens the float32 when it meets a float64 operand
    if isinstance(i, np.ndarray):
        return np.asarray(i, dtype=np.int32).view(np.float32).astype(np.float64)
    return struct.unpack("<f", struct.pack("<i", int(i)))[0]


# numba intrinsics: created, and numba imported, only when a kernel that uses them is compiled
# (numba.extending.intrinsic of the typing function below; see rotorfusion._jit.Intrinsic)
@intrinsic(python=_f32_bits_py)
def _f32_bits(typingctx, x):  # type: ignore[no-untyped-def]
    """Reinterpret a float32 as int32 (the bit pattern), without memory traffic."""
    from numba.core import types as nbtypes

    if x != nbtypes.float32:
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], context.get_value_type(nbtypes.int32))

    return nbtypes.int32(nbtypes.float32), codegen


@intrinsic(python=_bits_f32_py)
def _bits_f32(typingctx, i):  # type: ignore[no-untyped-def]
    """Reinterpret an int32 bit pattern as float32."""
    from numba.core import types as nbtypes

    if i != nbtypes.int32:
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], context.get_value_type(nbtypes.float32))

    return nbtypes.float32(nbtypes.int32), codegen


@kernel
def qmul(aw, ax, ay, az, bw, bx, by, bz):  # type: ignore[no-untyped-def]
    """Hamilton product (aw, ax, ay, az) ⊗ (bw, bx, by, bz)."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@kernel
def qrotate(w, x, y, z, vx, vy, vz):  # type: ignore[no-untyped-def]
    """v' = q ⊗ (0, v) ⊗ q* for a unit q, as v + w t + (x, y, z) × t with t = 2 (x, y, z) × v."""
    tx = TWO * (y * vz - z * vy)
    ty = TWO * (z * vx - x * vz)
    tz = TWO * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


@kernel
def fast_inv_sqrt_quake(x):  # type: ignore[no-untyped-def]
    """1/sqrt(x) by the bit trick with magic 0x5F3759DF and one Newton step (float32 bits)."""
    i = _f32_bits(np.float32(x))
    y = _bits_f32(np.int32(QUAKE_MAGIC - (i >> 1)))
    return y * (ONE_HALF - HALF * x * y * y)


@kernel
def fast_inv_sqrt_moroz(x):  # type: ignore[no-untyped-def]
    """1/sqrt(x) by Walczyk & Moroz's magic 0x5F1FFFF9 and their modified Newton step."""
    i = _f32_bits(np.float32(x))
    y = _bits_f32(np.int32(MOROZ_MAGIC - (i >> 1)))
    return y * (MOROZ_K1 * (MOROZ_K2 - x * y * y))


@kernel
def inv_sqrt(x, method):  # type: ignore[no-untyped-def]
    """1/sqrt(x) by ``method`` (ISQRT_EXACT, ISQRT_QUAKE or ISQRT_MOROZ)."""
    if method == ISQRT_QUAKE:
        return fast_inv_sqrt_quake(x)
    if method == ISQRT_MOROZ:
        return fast_inv_sqrt_moroz(x)
    return ONE / np.sqrt(x)
