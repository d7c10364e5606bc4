"""The paper's attitude from accelerometer and magnetometer: TRIAD and a DCM rotor (eqs. 5–10).

The sensor readings are orthogonalised (eq. 5, TRIAD): ``a = acc/|acc|`` (up),
``c = (a × m)/|a × m|`` (west) and ``m' = c × a`` (horizontal north). ``R = [m' c a]`` then
holds north, west and up as columns in sensor coordinates, so the natural earth frame is NWU.
The rotor is read from the column of the element matrix ``M`` (eq. 6) with the largest diagonal
``D_k`` (eqs. 7, 9), which is always ``>= 1``, so the method has no singular axis.

Eq. (8), the off-diagonal terms lost from the paper's text, for the sensor-to-earth rotor:
``N1 = a_y − c_z, N2 = m'_z − a_x, N3 = c_x − m'_y, P1 = a_y + c_z, P2 = a_x + m'_z,
P3 = c_x + m'_y``. Negating the three N gives the earth-to-sensor rotor.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import _scalar
from .._jit import kernel
from .._scalar import HALF, ONE, ZERO
from ._common import finish, prepare

__all__ = ["dcm"]

#: acc and mag closer to parallel than this (|â × m̂|², i.e. sin² of their angle) are rejected.
PARALLEL_EPS = 1e-12
#: :func:`dcm` passes readings whose largest component lies in ``[SCALE_LOW, SCALE_HIGH]`` as they
#: are and brings the others into ``[1, 2)`` by a power of two (see :func:`_reading_in_range`).
SCALE_LOW = 2.0 ** -16
SCALE_HIGH = 2.0 ** 16


@kernel
def dcm_nwu(ax, ay, az, mx, my, mz, isqrt):  # type: ignore[no-untyped-def]
    """Sensor-to-NWU rotor from one acc/mag pair, and whether the pair was usable.

    ``isqrt`` selects the inverse square root (``_scalar.ISQRT_*``). Returns
    ``(w, x, y, z, ok)``; when ``ok`` is False (a non-finite or zero vector, acc parallel
    to mag, or — with a fast inverse square root — a squared norm outside float32's normal
    range) the rotor is the identity and must not be used.

    The squared norms are taken as they come (see :func:`triad_rotor`): the filter calls this
    with sensor-range values; :func:`dcm` brings its inputs into range first.
    """
    return triad_rotor(ax, ay, az, mx, my, mz, False, isqrt)


@kernel
def triad_rotor(ax, ay, az, vx, vy, vz, unit, isqrt):  # type: ignore[no-untyped-def]
    """Eqs. (5)–(10): TRIAD with ``a`` primary and ``v`` secondary, then the DCM rotor.

    In eq. (5) the direction ``c = a × v / |a × v|`` does not depend on ``|a|``, so the two
    normalisations are independent and run side by side instead of one after the other (each
    is a square root and a division on the filter's critical path); with ``unit`` (``a`` is the
    up axis of the prediction, of unit length) the first one is skipped. Rejects zero,
    non-finite or parallel vectors and, with a fast inverse square root, squared norms outside
    float32's normal range; returns ``(w, x, y, z, ok)``.

    This is the filter's own normalisation, kept in its fast form: ``na * nv`` squares the
    squared norms, so it overflows for ``|a|, |v|`` above ~1e77 and underflows below ~1e-81,
    far outside the range of any sensor, where it rejects the sample (``ok`` False) rather than
    spend a scaling on the filter's critical path. The public :func:`dcm` brings ``acc`` and
    ``mag`` into range by powers of two first (exactly, :func:`_reading_in_range`), so it holds
    for every finite magnitude.
    """
    na = ax * ax + ay * ay + az * az
    nv = vx * vx + vy * vy + vz * vz
    cx = ay * vz - az * vy  # c = a × v, eq. (5)
    cy = az * vx - ax * vz
    cz = ax * vy - ay * vx
    nc = cx * cx + cy * cy + cz * cz
    if isqrt == _scalar.ISQRT_EXACT:
        usable = na > ZERO and nc > PARALLEL_EPS * na * nv and np.isfinite(nc)
    else:  # also inside the bit trick's range, which implies na > 0 and a finite nc
        usable = (_scalar.F32_MIN < na < _scalar.F32_MAX and _scalar.F32_MIN < nc < _scalar.F32_MAX
                  and nc > PARALLEL_EPS * na * nv)
    if not usable:
        return ONE, ZERO * ax, ZERO * ax, ZERO * ax, False
    if not unit:
        ka = _scalar.inv_sqrt(na, isqrt)
        ax, ay, az = ax * ka, ay * ka, az * ka
    kc = _scalar.inv_sqrt(nc, isqrt)
    cx, cy, cz = cx * kc, cy * kc, cz * kc
    nx = cy * az - cz * ay  # m' = c × a
    ny = cz * ax - cx * az
    nz = cx * ay - cy * ax
    w, x, y, z = dcm_rotor(nx, ny, nz, cx, cy, cz, ax, ay, az, isqrt)
    return w, x, y, z, True


@kernel
def dcm_rotor(nx, ny, nz, cx, cy, cz, ax, ay, az, isqrt):  # type: ignore[no-untyped-def]
    """Eqs. (6)–(10): the rotor of ``R = [m' c a]`` from the column of M with the largest D.

    ``k = argmax D_k`` (eq. 9) is found from the halved differences of the diagonals (eq. 7),
    ``D_0 − D_1 = 2(c_y + a_z)``, ``D_0 − D_2 = 2(m'_x + a_z)``, ``D_0 − D_3 = 2(m'_x + c_y)``,
    ``D_1 − D_2 = 2(m'_x − c_y)``, ``D_1 − D_3 = 2(m'_x − a_z)``, ``D_2 − D_3 = 2(c_y − a_z)``:
    two terms each instead of the four of the D themselves, and only the chosen D is formed.
    Where two D agree to rounding either column gives the rotor to rounding.
    """
    if cy + az >= ZERO and nx + az >= ZERO and nx + cy >= ZERO:
        d0 = ONE + nx + cy + az  # eq. (7)
        k = HALF * _scalar.inv_sqrt(d0, isqrt)
        return d0 * k, (ay - cz) * k, (nz - ax) * k, (cx - ny) * k
    if nx >= cy and nx >= az:
        d1 = ONE + nx - cy - az
        k = HALF * _scalar.inv_sqrt(d1, isqrt)
        return (ay - cz) * k, d1 * k, (cx + ny) * k, (ax + nz) * k
    if cy >= az:
        d2 = ONE - nx + cy - az
        k = HALF * _scalar.inv_sqrt(d2, isqrt)
        return (nz - ax) * k, (cx + ny) * k, d2 * k, (ay + cz) * k
    d3 = ONE - nx - cy + az
    k = HALF * _scalar.inv_sqrt(d3, isqrt)
    return (cx - ny) * k, (ax + nz) * k, (ay + cz) * k, d3 * k


@kernel
def _reading_in_range(x, y, z):  # type: ignore[no-untyped-def]
    """``(x, y, z)``, times a power of two if its largest component is outside ``[2**-16, 2**16]``.

    That factor brings the largest component into ``[1, 2)``; a power of two is exact, so the
    rotor is the same to the bit. Inside the range (every sensor's, in any unit or raw counts)
    the squared norms and the parallel test of :func:`triad_rotor` can neither overflow nor
    underflow, and lie in float32's normal range for the fast inverse square roots; there, and
    for zero or non-finite vectors (which :func:`triad_rotor` rejects), nothing is done.
    """
    m = max(abs(x), abs(y), abs(z))
    if ZERO < m < np.inf and not (SCALE_LOW <= m <= SCALE_HIGH):
        e = math.frexp(m)[1] - 1
        return math.ldexp(x, -e), math.ldexp(y, -e), math.ldexp(z, -e)
    return x, y, z


@kernel
def _dcm_loop(acc, mag, isqrt, out):  # type: ignore[no-untyped-def]
    for i in range(acc.shape[0]):
        ax, ay, az = _reading_in_range(acc[i, 0], acc[i, 1], acc[i, 2])
        mx, my, mz = _reading_in_range(mag[i, 0], mag[i, 1], mag[i, 2])
        w, x, y, z, ok = dcm_nwu(ax, ay, az, mx, my, mz, isqrt)
        if ok:
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = w, x, y, z
        else:
            out[i, 0] = out[i, 1] = out[i, 2] = out[i, 3] = np.nan


def dcm(acc: Any, mag: Any, *, frame: Any = "ENU", inv_sqrt: str = "exact") -> np.ndarray:
    """Sensor-to-earth orientation from accelerometer and magnetometer, the paper's DCM method.

    Parameters
    ----------
    acc : array_like, shape (..., 3)
        Specific force in the sensor frame (reads +g along up at rest); any unit and any
        finite magnitude (subnormal to ~1e308: readings outside ``[2**-16, 2**16]`` are
        scaled by a power of two first, exactly).
    mag : array_like, shape (..., 3)
        Magnetic field in the sensor frame; any unit and magnitude. Only its component
        orthogonal to ``acc`` is used (the dip angle does not matter).
    frame : Frame or str, default "ENU"
        Earth frame of the result. Magnetic north is taken as geographic north.
    inv_sqrt : {"exact", "quake", "moroz"}
        Inverse square root used in the normalisations (see :mod:`rotorfusion.fastmath`).

    Returns
    -------
    ndarray, shape (..., 4)
        Unit quaternions (to the inverse square root's precision). The sign follows eq. (9) and
        jumps between hemispheres along a motion; use :func:`rotorfusion.stateful.make_stateful`
        for continuity. Samples with a zero-length or non-finite vector or with acc parallel to
        mag (``sin²`` of their angle below :data:`PARALLEL_EPS`) are NaN (never an exception).
        The scaling of each sample by a power of two makes every squared norm lie in float32's
        normal range, so the fast ``inv_sqrt`` methods also work at any magnitude.

    Raises
    ------
    ValueError
        If a shape is not ``(..., 3)`` or the shapes do not broadcast.

    Examples
    --------
    >>> dcm([0, 0, 9.81], [0, 20, -40], frame="ENU").round(6)   # level, x east
    array([1., 0., 0., 0.])
    """
    a, m, shape, frame_q = prepare(acc, mag, frame)
    if inv_sqrt not in _scalar.ISQRT_METHODS:
        raise ValueError(
            f"inv_sqrt must be one of {sorted(_scalar.ISQRT_METHODS)}, got {inv_sqrt!r}"
        )
    out = np.empty((a.shape[0], 4))
    _dcm_loop(a, m, _scalar.ISQRT_METHODS[inv_sqrt], out)
    return finish(out, shape, frame_q)
