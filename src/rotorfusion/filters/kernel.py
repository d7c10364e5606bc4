"""The filter step, written once, and the batch loop around it.

Everything here is scalar numba code. The state is a small float array (``S_*`` indices), the
settings a coefficient array (``C_*`` indices) derived once from :class:`FilterParams` and the
output frame. The same :func:`step` serves the batch loop (:func:`run`), the per-sample
:meth:`rotorfusion.RotorFilter.update`, the pure-Python path and the operation counts.

Internally the orientation is sensor-to-NWU, the natural frame of the DCM rotor; the output
is rotated into the requested frame by one fixed product per sample.
"""

from __future__ import annotations

import numpy as np

from .. import _scalar
from .._jit import kernel
from .._scalar import HALF, ONE, SIXTH, TWO, ZERO
from ..stateful import stateful_scalar
from ..vectors.dcm import dcm_nwu

# state vector
S_QW, S_QX, S_QY, S_QZ = 0, 1, 2, 3  # orientation, sensor-to-NWU
S_BX, S_BY, S_BZ = 4, 5, 6  # gyro bias estimate, rad/s
S_INIT = 7  # 1.0 once initialised
NSTATE = 8

# coefficients
C_ISQRT = 0  # _scalar.ISQRT_*
C_ROTOR = 1  # 1 first order, 3 third order, 0 exact
C_STATEFUL = 2
C_HAS_MAG = 3
C_FW, C_FX, C_FY, C_FZ = 4, 5, 6, 7  # NWU → output frame rotor
NCOEF = 8

# per-sample flags
FLAG_GYR_INVALID = 1  # non-finite gyro: the state was held
FLAG_ACC_INVALID = 2  # non-finite or zero acc: no correction (gyro-only prediction)
FLAG_MAG_INVALID = 4  # unusable mag (non-finite, zero, parallel to acc): inclination only
FLAG_INITIALIZED = 8  # the state was (re)initialised from this sample's measurement
FLAG_UNINITIALIZED = 16  # no valid measurement yet: the output is NaN
FLAGS_INVALID = FLAG_GYR_INVALID | FLAG_ACC_INVALID | FLAG_MAG_INVALID | FLAG_UNINITIALIZED

ROTOR_FIRST, ROTOR_THIRD, ROTOR_EXACT = 1, 3, 0


@kernel
def gyro_rotor(hx, hy, hz, order):  # type: ignore[no-untyped-def]
    """The rotor of a body rotation by ``2h`` rad (``h = ω dt / 2``), eqs. (11)–(12).

    ``order`` 1: the paper's ``(1 − |h|²/2, h)``; 3: ``(1 − |h|²/2, h (1 − |h|²/6))``,
    i.e. ``(1 − θ²/8, (ω dt/2)(1 − θ²/24))``; 0: the exact ``(cos|h|, h sin|h|/|h|)``.
    """
    h2 = hx * hx + hy * hy + hz * hz
    if order == ROTOR_EXACT:
        n = np.sqrt(h2)
        if n > 1e-4:
            w = np.cos(n)
            s = np.sin(n) / n
        else:  # Taylor series: exact to rounding below 1e-4 rad
            w = ONE - HALF * h2
            s = ONE - SIXTH * h2
        return w, hx * s, hy * s, hz * s
    w = ONE - HALF * h2  # eq. (12) with |v_ω| = |ω dt / 2|
    if order == ROTOR_THIRD:
        s = ONE - SIXTH * h2
        return w, hx * s, hy * s, hz * s
    return w, hx, hy, hz


@kernel
def north_in_sensor(qw, qx, qy, qz):  # type: ignore[no-untyped-def]
    """NWU north (x axis) in sensor coordinates: the first row of the rotation matrix of q."""
    return (
        ONE - (qy * qy + qz * qz) * TWO,
        (qx * qy - qw * qz) * TWO,
        (qx * qz + qw * qy) * TWO,
    )


@kernel
def step(st, cf, gx, gy, gz, ax, ay, az, mx, my, mz, dt, k):  # type: ignore[no-untyped-def]
    """Advance the state ``st`` (in place) by one sample; returns the sample's flags.

    ``k = 1 − α`` is the weight of the measured rotor (eq. 16).
    """
    flags = 0
    qw, qx, qy, qz = st[S_QW], st[S_QX], st[S_QY], st[S_QZ]
    init = st[S_INIT] != ZERO
    isqrt = int(cf[C_ISQRT])
    if not (np.isfinite(gx) and np.isfinite(gy) and np.isfinite(gz)):
        return flags | FLAG_GYR_INVALID | (0 if init else FLAG_UNINITIALIZED)  # hold the state
    if init:
        # 1. gyro rotor from the bias-corrected rate, eqs. (11)–(12)
        hx = (gx - st[S_BX]) * dt * HALF
        hy = (gy - st[S_BY]) * dt * HALF
        hz = (gz - st[S_BZ]) * dt * HALF
        rw, rx, ry, rz = gyro_rotor(hx, hy, hz, int(cf[C_ROTOR]))
        # 2. prediction p = q ⊗ q_ω: body-frame rates act on the right (eq. (14) corrected)
        qw, qx, qy, qz = _scalar.qmul(qw, qx, qy, qz, rw, rx, ry, rz)
    # 3. the measured rotor, eqs. (5)–(10)
    ok = False
    sw, sx, sy, sz = ONE, ZERO, ZERO, ZERO
    if np.isfinite(ax) and np.isfinite(ay) and np.isfinite(az) and (
            ax * ax + ay * ay + az * az) > ZERO:
        if cf[C_HAS_MAG] != ZERO:
            sw, sx, sy, sz, ok = dcm_nwu(ax, ay, az, mx, my, mz, isqrt)
            if not ok:
                flags |= FLAG_MAG_INVALID
        if not ok:
            # inclination only: the heading of the prediction stands in for the magnetometer
            if init:
                vx, vy, vz = north_in_sensor(qw, qx, qy, qz)
            else:
                vx, vy, vz = ONE, ZERO, ZERO
            sw, sx, sy, sz, ok = dcm_nwu(ax, ay, az, vx, vy, vz, isqrt)
            if not ok:  # acc along the stand-in (only possible before initialisation)
                sw, sx, sy, sz, ok = dcm_nwu(ax, ay, az, ZERO, ONE, ZERO, isqrt)
    else:
        flags |= FLAG_ACC_INVALID
    if ok:
        if not init:
            qw, qx, qy, qz = sw, sx, sy, sz
            init = True
            flags |= FLAG_INITIALIZED
        else:
            if cf[C_STATEFUL] != ZERO:  # eqs. (3)–(4) against the prediction (Fig. 5)
                sw, sx, sy, sz = stateful_scalar(sw, sx, sy, sz, qw, qx, qy, qz)
            a = ONE - k  # eq. (16): α p + (1 − α) s
            qw = a * qw + k * sw
            qx = a * qx + k * sx
            qy = a * qy + k * sy
            qz = a * qz + k * sz
    if not init:
        return flags | FLAG_UNINITIALIZED
    # 4. renormalise every step (without it |q| decays and eq. (19) returns NaN)
    n = _scalar.inv_sqrt(qw * qw + qx * qx + qy * qy + qz * qz, isqrt)
    st[S_QW], st[S_QX], st[S_QY], st[S_QZ] = qw * n, qx * n, qy * n, qz * n
    st[S_INIT] = ONE
    return flags


@kernel
def write_output(st, cf, flags, out_q, i):  # type: ignore[no-untyped-def]
    """out_q[i] = (NWU → frame) ⊗ q, or NaN before initialisation."""
    if flags & FLAG_UNINITIALIZED:
        out_q[i, 0] = out_q[i, 1] = out_q[i, 2] = out_q[i, 3] = np.nan
        return
    w, x, y, z = _scalar.qmul(cf[C_FW], cf[C_FX], cf[C_FY], cf[C_FZ],
                              st[S_QW], st[S_QX], st[S_QY], st[S_QZ])
    out_q[i, 0], out_q[i, 1], out_q[i, 2], out_q[i, 3] = w, x, y, z


@kernel
def run(gyr, acc, mag, dt, k, cf, st, out_q, out_flags):  # type: ignore[no-untyped-def]
    """The batch loop: ``step`` over every sample.

    ``dt`` and ``k`` have one entry (constant) or one per sample; ``mag`` has one row per sample
    or, when ``cf[C_HAS_MAG]`` is 0, any number of rows (unused).
    """
    n = gyr.shape[0]
    var_dt = dt.shape[0] > 1
    var_k = k.shape[0] > 1
    has_mag = cf[C_HAS_MAG] != ZERO
    for i in range(n):
        j = i if has_mag else 0
        flags = step(st, cf, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1], acc[i, 2],
                     mag[j, 0], mag[j, 1], mag[j, 2], dt[i if var_dt else 0],
                     k[i if var_k else 0])
        out_flags[i] = flags
        write_output(st, cf, flags, out_q, i)
