"""The stateful rotor of Kusaka & Tanaka (2022), eqs. (3)–(4).

``q`` and ``-q`` are the same attitude, so a rotor recomputed from measurements at every sample
may jump between the two hemispheres (the double cover). The stateful rotor picks, at each
sample, the sign whose dot product with the previous state is non-negative:

    J = q_i · q̂_{i-1}            (eq. 3)
    q̂_i = sign(J) q_i             (eq. 4), with sign(0) = +1

sign(0) must be +1: a zero factor would turn the rotor into (0, 0, 0, 0) for ever.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _scaling
from ._jit import kernel
from ._validation import FloatArray, check_quaternions

__all__ = ["make_stateful", "stateful_sign"]


@kernel
def stateful_scalar(w, x, y, z, rw, rx, ry, rz):  # type: ignore[no-untyped-def]
    """(w, x, y, z) or its negative, whichever has a non-negative dot with the reference.

    The dot product is taken as it comes: the filter calls this with unit rotors. The public
    :func:`stateful_sign` and :func:`make_stateful` scale their inputs by powers of two first,
    so that it cannot overflow or underflow for any finite magnitude.
    """
    if w * rw + x * rx + y * ry + z * rz < 0.0:  # eq. (3); eq. (4) with sign(0) = +1
        return -w, -x, -y, -z
    return w, x, y, z


def stateful_sign(q: Any, reference: Any) -> FloatArray:
    """Return ``q`` or ``-q``, whichever has a non-negative dot product with ``reference``.

    Parameters
    ----------
    q, reference : array_like, shape (..., 4)
        Scalar-first quaternions; leading axes broadcast. Neither needs unit norm: any finite
        magnitudes (the sign of ``J`` is found after scaling both by powers of two, so it
        neither overflows nor underflows).

    Returns
    -------
    ndarray, shape (..., 4)
        ``sign(J) q`` with ``J = q · reference`` (eqs. 3–4) and ``sign(0) = +1``. A NaN in
        either argument leaves ``q`` as it is.

    Examples
    --------
    >>> stateful_sign([-1.0, 0, 0, 0], [1.0, 0, 0, 0])
    array([ 1., -0., -0., -0.])
    """
    q = check_quaternions(q, "q")
    reference = check_quaternions(reference, "reference")
    j = np.sum(_scaling.scaled(q) * _scaling.scaled(reference), axis=-1, keepdims=True)
    return np.where(j < 0.0, -q, q)


@kernel
def _make_stateful_loop(quats, scaled, rw, rx, ry, rz, out):  # type: ignore[no-untyped-def]
    # the signs are chosen on ``scaled`` (``quats`` times a power of two per row) and applied
    # to ``quats``
    for i in range(quats.shape[0]):
        w, x, y, z = scaled[i, 0], scaled[i, 1], scaled[i, 2], scaled[i, 3]
        if not (np.isfinite(w) and np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            out[i, 0] = out[i, 1] = out[i, 2] = out[i, 3] = np.nan
            continue
        sw, sx, sy, sz = stateful_scalar(w, x, y, z, rw, rx, ry, rz)
        kept = sw == w and sx == x and sy == y and sz == z
        for j in range(4):
            out[i, j] = quats[i, j] if kept else -quats[i, j]
        rw, rx, ry, rz = sw, sx, sy, sz


def make_stateful(quats: Any, initial: Any = None) -> FloatArray:
    """Apply the stateful rotor along a sequence: each sample against the previous output.

    Works on the output of any algorithm (DCM, FQA, SAAM, another filter), so it takes plain
    arrays.

    Parameters
    ----------
    quats : array_like, shape (N, 4)
        A time series of scalar-first quaternions (any norm, any finite magnitude: the dot
        products are taken after scaling each sample by a power of two).
    initial : array_like, shape (4,), optional
        The state before the first sample, ``q̂_0`` of the paper. Defaults to the first finite
        sample, so that sample keeps its sign.

    Returns
    -------
    ndarray, shape (N, 4)
        The same rotations with signs chosen for continuity. Non-finite samples stay NaN and do
        not change the state: the next sample is compared with the last finite output.

    Examples
    --------
    >>> q = [[1.0, 0, 0, 0], [-0.99, -0.1, 0, 0], [0.98, 0.2, 0, 0]]
    >>> make_stateful(q)[:, 0]
    array([1.  , 0.99, 0.98])
    """
    q = check_quaternions(quats, "quats")
    if q.ndim != 2:
        raise ValueError(f"quats must have shape (N, 4), got shape {q.shape}")
    out = np.empty_like(q)
    if initial is None:
        finite = np.flatnonzero(np.isfinite(q).all(axis=1))
        ref = q[finite[0]] if finite.size else np.array([1.0, 0.0, 0.0, 0.0])
    else:
        ref = check_quaternions(initial, "initial")
        if ref.shape != (4,):
            raise ValueError(f"initial must have shape (4,), got shape {ref.shape}")
        if not np.isfinite(ref).all():
            raise ValueError(f"initial must be finite, got {ref}")
    if q.shape[0]:
        ref = _scaling.scaled(ref)
        _make_stateful_loop(np.ascontiguousarray(q), np.ascontiguousarray(_scaling.scaled(q)),
                            ref[0], ref[1], ref[2], ref[3], out)
    return out
