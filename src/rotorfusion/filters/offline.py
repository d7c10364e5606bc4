"""Offline (non-causal) smoothing: forward, backward and forward again, on one hemisphere.

1. A causal forward pass over the recording; its final state carries a converged gyro bias.
2. A backward pass over the time-reversed recording (gyro negated, so the bias is negated too),
   started from that final state: it knows the bias from the first sample on.
3. A second forward pass started from the backward pass's bias and orientation at sample 0.
4. The estimate is the normalised mean of passes 2 and 3, the backward rotor first made
   stateful against the forward one (eqs. 3–4) so that the mean never mixes hemispheres.

Every pass is the same compiled step as the online filter.
"""

from __future__ import annotations

import numpy as np

from .. import quaternion as quat
from .._validation import FloatArray
from ..conventions import Frame
from ..stateful import stateful_sign
from . import kernel as K
from .engine import run_pass
from .params import FilterParams
from .result import FusionResult

__all__ = ["smooth"]

_SIGNED = [K.S_BX, K.S_BY, K.S_BZ, K.S_GLX, K.S_GLY, K.S_GLZ]  # state entries odd in the gyro


def _reverse_state(st: np.ndarray) -> np.ndarray:
    out = st.copy()
    out[_SIGNED] = -out[_SIGNED]
    return out


def smooth(g: FloatArray, a: FloatArray, m: FloatArray | None, dt: np.ndarray,
           params: FilterParams, frame: Frame, st0: np.ndarray) -> FusionResult:
    """Forward–backward smoothing of validated arrays; see the module docstring.

    ``g``, ``a``, ``m`` (N, 3) as :func:`rotorfusion.fuse` checked them (``m`` None for
    6-axis), ``dt`` (1,) or (N,), s, ``st0`` the state before sample 0 (not changed). Returns
    the :class:`FusionResult` of :func:`rotorfusion.fuse` with ``offline=True``: ``quat`` in
    ``frame``, the flags of the last forward pass, the bias and gates averaged over the last
    two passes.
    """
    n = g.shape[0]
    if n < 2:
        return run_pass(g, a, m, dt, params, frame, st0.copy())
    st = st0.copy()
    run_pass(g, a, m, dt, params, frame, st)  # pass 1: only its final state is used
    # pass 2 (backward): reversed sample j is original sample i = n-1-j; it integrates the rate
    # of the interval (i, i+1] backwards, -g[i+1] over dt[i+1]
    stb = _reverse_state(st)
    gb = np.empty_like(g)
    gb[1:] = -g[:0:-1]
    gb[0] = stb[K.S_BX:K.S_BZ + 1]  # no motion at the first reversed sample
    dtb = dt if dt.shape[0] == 1 else np.concatenate([dt[-1:], dt[:0:-1]])
    back = run_pass(gb, a[::-1], None if m is None else m[::-1], dtb, params, frame, stb)
    # pass 3 (forward again) from the backward pass's view of sample 0
    st2 = _reverse_state(stb)
    fwd = run_pass(g, a, m, dt, params, frame, st2)
    qb = back.quat[::-1]
    q = quat.normalize(fwd.quat + stateful_sign(qb, fwd.quat))
    bias = 0.5 * (fwd.bias - back.bias[::-1])
    gate = 0.5 * (fwd.gate + back.gate[::-1])
    return FusionResult(quat=q, flags=fwd.flags, frame=frame, bias=bias, gate=gate,
                        mag_offset=fwd.mag_offset)
