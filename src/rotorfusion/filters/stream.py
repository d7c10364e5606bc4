"""The streaming front end: :class:`RotorFilter`, one sample at a time, with a state that can be
saved and resumed.

``update`` hands each sample to the compiled step through the C fast path
(``rotorfusion._fastupdate`` calling the engine's per-sample step,
:func:`.engine.update_address`); whatever that path does not take goes through
:meth:`RotorFilter._update_python` and the engine's per-sample kernel
(:func:`.engine.update_kernel`). The step is the batch loop's (:func:`rotorfusion.fuse`).
"""

from __future__ import annotations

import functools
import math
import types
from typing import Any

import numpy as np

from .._validation import FloatArray, check_positive_finite, check_vectors
from ..conventions import Frame, change_frame
from . import engine as E
from . import kernel as K
from .coefficients import check_params, coefficients, initial_state, mag_offset_of, measurement_weight
from .params import FilterParams

_fastupdate: types.ModuleType | None
try:  # the C fast path of RotorFilter.update, an optional extension (see setup.py)
    from .. import _fastupdate
except ImportError:  # pragma: no cover - built wherever a C compiler was found
    _fastupdate = None

__all__ = ["STATE_VERSION", "RotorFilter"]

#: Layout of :attr:`RotorFilter.state` ("internal" holds ``kernel.NSTATE`` entries); versions 1
#: and 2 (before the gyro-aided hard-iron fit), 3 (before the bias regressor in motion) and 4
#: (before the acc low-pass was kept in two parts), 5 and 6 (before the bias in motion, then the
#: corrections, ran once per period) are still read: orientation, bias and initialisation only.
STATE_VERSION = 7


def _row_views(buf: np.ndarray) -> list[FloatArray]:
    """The BLOCK output rows of a buffer, each an array of its own handed out once."""
    return list(buf[K.NBUF:].reshape(K.BLOCK, 4))


def _one_sample(x: Any, name: str) -> FloatArray:
    shape = np.shape(x) if isinstance(x, (np.ndarray, list, tuple)) else None
    if shape is not None and shape not in ((3,), (1, 3)):
        raise ValueError(f"{name} must be one sample of shape (3,), got shape {shape}")
    v = np.array(check_vectors(x, name), dtype=np.float64)  # a fresh, writeable C copy
    if v.size != 3:
        raise ValueError(f"{name} must be one sample of shape (3,), got shape {v.shape}")
    return v.reshape(3)


class RotorFilter:
    """The stateful rotor filter, one sample at a time (for live streams).

    Parameters
    ----------
    params : FilterParams, optional
        Filter settings; ``FilterParams()`` by default.
    rate : float, optional
        Sampling rate, Hz; then ``update`` may omit ``dt``.
    frame : Frame or str, default ENU
        Earth frame of the output and of ``q0``.
    q0 : array_like (4,), optional
        Initial orientation; by default the first valid measurement initialises the filter.

    Examples
    --------
    >>> f = RotorFilter(rate=100.0)
    >>> q = f.update([0.0, 0.0, 0.1], [0.0, 0.0, 9.81], [0.0, 20.0, -40.0])
    >>> q.round(6)
    array([1., 0., 0., 0.])
    """

    def __init__(self, params: FilterParams | None = None, *, rate: float | None = None,
                 frame: Frame | str = Frame.ENU, q0: Any = None) -> None:
        self._params = check_params(params)
        self._frame = Frame.parse(frame)
        self._dt = None if rate is None else 1.0 / check_positive_finite(rate, "rate")
        # one buffer holds all the kernel reads and writes (kernel.B_* layout): the state, the
        # coefficients, dt and its weights, the flags, and the rows update() returns
        self._buf = np.zeros(K.NBUF + 4 * K.BLOCK)
        self._buf[K.B_STATE:K.B_STATE + K.NSTATE] = initial_state(q0, self._frame)
        self._buf[K.B_CF_MAG:K.B_CF_MAG + K.NCOEF] = coefficients(self._params, self._frame, True)
        self._buf[K.B_CF_NOMAG:K.B_CF_NOMAG + K.NCOEF] = coefficients(self._params,
                                                                       self._frame, False)
        self._rows = _row_views(self._buf)
        self._dt_set = math.nan  # the dt whose weights are in the buffer
        self._nomag = np.empty(0)
        self._spec = E.spec_constants(self._buf[K.B_CF_MAG:K.B_CF_MAG + K.NCOEF])
        if self._dt is not None:
            self._set_dt(self._dt)
        # update() hands each sample to the C fast path when it is built (rotorfusion._fastupdate:
        # float64 (3,) vectors, no dt argument, straight to the compiled step); anything else
        # takes _update_python, which converts and checks, sets the time step and calls the C
        # step (without the extensions: the same step through numba's dispatcher, or without
        # numba its pure-Python twin, engine.update_kernel)
        self._fast: Any = self._update_python
        self._c: Any = None
        self._c_step: Any = None
        address = None if _fastupdate is None else E.update_address(self._spec)
        if address is not None and _fastupdate is not None:
            self._c = self._fast = _fastupdate.Updater(
                address, self._buf, self._rows, self._update_python,
                self._new_block, K.B_DT, K.B_NOMAG,
                math.nan if self._dt is None else self._buf[K.B_DT], K.UPDATE_FULL,
                self._buf.shape[0])
            self._c_step = self._c.step

    @property
    def params(self) -> FilterParams:
        """The filter settings."""
        return self._params

    @property
    def frame(self) -> Frame:
        """Earth frame of the output."""
        return self._frame

    @property
    def _st(self) -> np.ndarray:
        return self._buf[K.B_STATE:K.B_STATE + K.NSTATE]

    @property
    def quat(self) -> FloatArray:
        """Current orientation (4,), sensor-to-earth in :attr:`frame`; NaN before initialisation."""
        if self._st[K.S_INIT] == 0.0:
            return np.full(4, np.nan)
        return change_frame(self._st[:4], Frame.NWU, self._frame)

    @property
    def valid(self) -> bool:
        """Whether the last update's sensors were all usable (as ``FusionResult.valid``)."""
        return (self.flags & K.FLAGS_INVALID) == 0

    @property
    def flags(self) -> int:
        """Flags of the last update (``rotorfusion.filters.kernel.FLAG_*``)."""
        return int(self._buf[K.B_FLAGS:K.B_FLAGS + 1].view(np.uint8)[0])

    def _set_dt(self, dt: Any) -> None:
        value = check_positive_finite(dt, "dt")
        self._buf[K.B_DT] = value
        self._buf[K.B_K:K.B_K + 2] = measurement_weight(self._params, np.array([value]))[0]
        self._dt_set = value

    def update(self, gyr: Any, acc: Any, mag: Any = None, dt: float | None = None) -> FloatArray:
        """Process one sample and return the new orientation (4,).

        Parameters
        ----------
        gyr, acc, mag : array_like (3,)
            One sample, units as in :func:`fuse`; ``mag`` may be omitted (6-axis).
        dt : float, optional
            Time since the previous sample, s; defaults to ``1/rate``.

        Returns
        -------
        ndarray (4,)
            Sensor-to-earth orientation in :attr:`frame`: an array of its own, never written
            again (a row of a block of results that later calls do not reuse).

        Notes
        -----
        Float64 arrays of 3 contiguous entries (e.g. rows of an (N, 3) array) go straight to the
        compiled step; anything else (lists, float32, views with strides) is converted first.
        The results are those of :func:`fuse` over the same samples, to rounding: both run
        the same build of the step, compiled once into the batch loop and once for one
        sample, and LLVM may fuse a multiply–add differently in the two (differences of a
        few 1e-16). A stream resumed from :attr:`state` equals the unbroken stream to the bit.
        """
        return self._fast(gyr, acc, mag, dt)  # type: ignore[no-any-return]

    def _update_python(self, gyr: Any, acc: Any, mag: Any = None,
                       dt: float | None = None) -> FloatArray:
        """:meth:`update` for every call the C fast path does not take (another ``dt``, lists,
        float32, strided views, wrong shapes): set the time step, convert and check, then run
        the C step; without the extension, the same step through numba's dispatcher (or its
        pure-Python twin where numba is not installed)."""
        if dt is None:
            if self._dt_set != self._dt:  # no rate, or the last sample had another dt
                if self._dt is None:
                    raise ValueError("dt is required when the filter was created without rate")
                self._set_dt(self._dt)
        elif dt != self._dt_set:
            self._set_dt(dt)
        if self._c_step is not None:  # the C step, on what it takes (nothing else compiled)
            try:
                return self._c_step(gyr, acc, mag)  # type: ignore[no-any-return]
            except TypeError:  # not float64 contiguous vectors: convert, checking each one
                g, a = _one_sample(gyr, "gyr"), _one_sample(acc, "acc")
                m = None if mag is None else _one_sample(mag, "mag")
                return self._c_step(g, a, m)  # type: ignore[no-any-return]
        try:
            row = self._kernel(self._buf, gyr, acc, self._nomag if mag is None else mag)
        except TypeError:  # not float64 contiguous vectors: convert, checking each argument
            gyr, acc = _one_sample(gyr, "gyr"), _one_sample(acc, "acc")
            mag = None if mag is None else _one_sample(mag, "mag")
            row = self._kernel(self._buf, gyr, acc, self._nomag if mag is None else mag)
        if row < 0:
            row = self._retry(row, gyr, acc, mag)
        return self._rows[row]

    @functools.cached_property
    def _kernel(self) -> Any:
        """The per-sample kernel (numba's, or its twin), loaded on first use (only without the
        C extension)."""
        return E.update_kernel(self._spec)

    def _new_block(self) -> None:
        """A new buffer for the next BLOCK results; the rows handed out stay with the old one."""
        buf = np.empty_like(self._buf)
        buf[:K.NBUF] = self._buf[:K.NBUF]
        buf[K.B_ROW] = 0.0
        self._buf, self._rows = buf, _row_views(buf)
        if self._c is not None:
            self._c.bind(buf, self._rows)

    def _retry(self, code: int, gyr: Any, acc: Any, mag: Any) -> int:
        """The rare outcomes of the kernel: a full buffer (take a new one) or a wrong length."""
        if code == K.UPDATE_FULL:
            self._new_block()
            code = self._kernel(self._buf, gyr, acc, self._nomag if mag is None else mag)
            if code >= 0:
                return int(code)
        name, x = (("gyr", gyr), ("acc", acc), ("mag", mag))[-code - 1]
        raise ValueError(f"{name} must be one sample of shape (3,), got shape {np.shape(x)}")

    @property
    def state(self) -> dict[str, Any]:
        """The filter's state as a plain, JSON-serialisable dict (floats round-trip exactly)."""
        return {
            "version": STATE_VERSION,
            "quat_nwu": [float(v) for v in self._st[K.S_QW:K.S_QZ + 1]],
            "gyr_bias": [float(v) for v in self._st[K.S_BX:K.S_BZ + 1]],
            "initialized": bool(self._st[K.S_INIT] != 0.0),
            "mag_offset_ut": [float(v) for v in mag_offset_of(self._st)],
            "internal": [float(v) for v in self._st],
            "params": self._params.to_dict(),
            "frame": self._frame.value,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :attr:`state`; on any error the filter is left unchanged.

        The parameters and frame stored in the dict must match this filter's.
        """
        if not isinstance(state, dict):
            raise TypeError(f"state must be a dict, got {type(state).__name__}")
        missing = sorted({"version", "quat_nwu", "gyr_bias", "initialized"} - set(state))
        if missing:
            raise ValueError(f"state is missing the key(s) {missing}")
        if state["version"] not in (1, 2, 3, 4, 5, 6, STATE_VERSION):
            raise ValueError(f"state version {state['version']!r} is not supported "
                             f"(expected 1 to {STATE_VERSION})")
        q = np.asarray(state["quat_nwu"], dtype=float)
        b = np.asarray(state["gyr_bias"], dtype=float)
        if q.shape != (4,) or not np.isfinite(q).all():
            raise ValueError(f"state['quat_nwu'] must be 4 finite numbers, got {state['quat_nwu']!r}")
        if b.shape != (3,) or not np.isfinite(b).all():
            raise ValueError(f"state['gyr_bias'] must be 3 finite numbers, got {state['gyr_bias']!r}")
        if not isinstance(state["initialized"], bool):
            raise ValueError("state['initialized'] must be a bool")
        if "params" in state and FilterParams.from_dict(state["params"]) != self._params:
            raise ValueError("state was saved by a filter with other params")
        if "frame" in state and Frame.parse(state["frame"], "state['frame']") != self._frame:
            raise ValueError(f"state was saved in frame {state['frame']}, this filter uses "
                             f"{self._frame.value}")
        st = np.zeros(K.NSTATE)
        # an older state (another layout of the internal entries) keeps its orientation and bias;
        # the rest of the filter learns anew
        if "internal" in state and state["version"] == STATE_VERSION:
            internal = np.asarray(state["internal"], dtype=float)
            if internal.shape != (K.NSTATE,) or not np.isfinite(internal).all():
                raise ValueError(f"state['internal'] must be {K.NSTATE} finite numbers")
            st[:] = internal
        st[K.S_QW:K.S_QZ + 1] = q
        st[K.S_BX:K.S_BZ + 1] = b
        st[K.S_INIT] = 1.0 if state["initialized"] else 0.0
        self._buf[K.B_STATE:K.B_STATE + K.NSTATE] = st
