"""The filter step, written once, and the batch loop around it.

Everything here is scalar numba code. The state is a small float array (``S_*`` indices), the
settings a coefficient array (``C_*`` indices) derived once from :class:`FilterParams` and the
output frame. The same :func:`step` serves the batch loop (:func:`run`), the per-sample
:meth:`rotorfusion.RotorFilter.update`, the pure-Python path and the operation counts.

Internally the orientation is sensor-to-NWU, the natural frame of the DCM rotor; the output
is rotated into the requested frame by one fixed product per sample.
"""

from __future__ import annotations

# `numba` (from _jit) is a stand-in: numba itself is imported when a kernel is first compiled
import numpy as np

from .. import _scalar
from .._jit import kernel, numba, stack_copy
from .._scalar import HALF, ONE, ONE_HALF, SIXTH, TWO, ZERO
from ..stateful import stateful_scalar
from ..vectors.dcm import PARALLEL_EPS, dcm_nwu

# state vector
S_QW, S_QX, S_QY, S_QZ = 0, 1, 2, 3  # orientation, sensor-to-NWU
S_BX, S_BY, S_BZ = 4, 5, 6  # gyro bias estimate, rad/s
S_INIT = 7  # 1.0 once initialised
S_GLX, S_GLY, S_GLZ = 8, 9, 10  # low-passed gyro (rest detection), rad/s
S_ALX, S_ALY, S_ALZ = 11, 12, 13  # low-passed acc (rest detection), m/s²
S_REST_T = 14  # time the sensor has looked still, s
S_GNORM = 15  # reference |acc| (learned at rest), m/s²
S_MNORM = 16  # reference |mag| (learned while undisturbed), µT
S_MDIP = 17  # reference sine of the dip: â·m̂ (learned while undisturbed)
S_MREJ_T = 18  # time the magnetometer has been rejected, s
S_GATE_I, S_GATE_H = 19, 20  # the last sample's inclination and heading gate, [0, 1]
# the earth-frame acc low-pass f = t + m (NWU), m/s², in two parts (see split_correction): t, the
# low-pass turned with every inclination correction (the acc averaged in the frame the gyro
# follows), and m, the memory of those corrections (what t would not have been turned by had it
# stayed in the earth frame of the prediction)
S_AEX, S_AEY, S_AEZ = 21, 22, 23  # t
S_AREJ_T = 24  # time the acc has been implausible against its reference norm, s
S_NI, S_NH = 25, 26  # start-up weights of the inclination and heading corrections (1/n; 0: settled)
S_MREF = 27  # 1 once a magnetic reference (norm and dip) has been accepted
S_MCN, S_MCD, S_MCT = 28, 29, 30  # candidate field: norm, dip sine, time it has been steady, s
S_REST_SEEN = 31  # 1 once rest was detected (the gravity reference is then a measured one)
# online hard-iron estimate: the field read in the sensor frame is m = Gᵀ M + h, with G the
# attitude the gyro alone integrates (from the fit's first sample), M the field in G's frame and h
# the hard iron; recursive least squares on θ = (h, M) in units of the first field norm S_HS
S_HS = 32  # scale of the fit: the norm of the first field, µT (0 until the first sample)
S_HX, S_HY, S_HZ = 33, 34, 35  # θ: hard iron h / S_HS …
S_HMX, S_HMY, S_HMZ = 36, 37, 38  # … and the field M / S_HS in the gyro frame
S_HP = 39  # the 6×6 matrix P of the fit, upper triangle row by row: 39 … 59
S_HVR, S_HVC, S_HMR = 60, 61, 62  # averaged squared spread of |m| raw and corrected; mean |m|
S_HOK = 63  # 1 while the estimate is applied (corrected field steadier than raw), 2 once h is
# fixed in every direction too, else 0
S_HGW, S_HGX, S_HGY, S_HGZ = 64, 65, 66, 67  # G: the gyro-only attitude of the fit
S_HTURN = 68  # the angle the gyro frame turned since the fit's last update, rad
S_HSEEN = 69  # the angle turned since the estimate was last switched (capped), rad
S_HDT = 70  # the time since the fit's last update, s
S_BN = 71  # 1 / the gain of the bias in motion, s² (0: nothing observed yet; −1: settled)
S_BF = 72  # Φ: the sensor-to-NWU rotation matrix low-passed (row by row), 72 … 80
S_AMX, S_AMY, S_AMZ = 81, 82, 83  # m, the corrections' memory of the acc low-pass (NWU), m/s²
S_AVL = 84  # the vertical of t low-passed over tau, m/s²: the gravity the corrections turn
S_CDT = 85  # the time since the corrections last ran (split corrections), s
S_CKI, S_CKH = 86, 87  # the inclination and heading weights gathered since then, 1 − Π(1 − k)
S_MEN, S_MEW, S_MEU = 88, 89, 90  # the usable fields since then, summed in the frame of p, µT
S_MEK = 91  # their number
S_HLW, S_HLX, S_HLY, S_HLZ = 92, 93, 94, 95  # the attitude the corrections last left (0: none yet)
S_HDUE = 96  # 1 while the hard-iron fit's reading is due (taken at the next sample with a field)
NSTATE = 97

#: After this long implausible, the current acc (mag) norm becomes the reference, s: a first
#: sample that was a glitch cannot lock the corrections out for ever.
REFERENCE_RESET_S = 2.0

# coefficients
C_ISQRT = 0  # _scalar.ISQRT_*
C_ROTOR = 1  # 1 first order, 3 third order, 0 exact
C_STATEFUL = 2
C_HAS_MAG = 3
C_FW, C_FX, C_FY, C_FZ = 4, 5, 6, 7  # NWU → output frame rotor
C_SPLIT = 8  # 1: separate inclination and heading corrections (three-way blend)
C_REST = 9  # 1: gyro bias estimation at rest
C_REST_LP = 10  # 1 / rest filter time constant, 1/s
C_REST_GYR2 = 11  # rest threshold on the gyro, (rad/s)²
C_REST_ACC2 = 12  # rest threshold on the acc, (m/s²)²
C_REST_MIN_T = 13  # time still before rest is declared, s
C_BIAS_REST = 14  # 1 / time constant of the bias update at rest, 1/s
C_BIAS_KI = 15  # integral gain of the bias update in motion, 1/s
C_BIAS_CLIP = 16  # largest bias on each axis, rad/s
C_ACC_ITOL = 17  # 1 / the | |acc| − g | that closes the inclination gate, s²/m (0: no gate)
C_MAG_ITOL = 18  # 1 / the relative deviation of |mag| that closes the heading gate (0: no gate)
C_DIP_ITOL = 19  # 1 / the deviation of the dip sine that closes the heading gate (0: no gate)
C_MAG_REF_LP = 20  # 1 / time constant of the magnetic reference, 1/s
C_MAG_REJ_T = 21  # after this long rejected, the current field becomes the reference, s
C_ACC_LP = 22  # 1 / time constant of the earth-frame acc low-pass, 1/s (0: off)
C_GAP = 23  # a time step longer than this re-initialises the filter, s
C_GYR_RANGE = 24  # gyro full scale, rad/s: a component at or beyond it is saturated
C_ACC_RANGE = 25  # accelerometer full scale, m/s²
C_FRAME = 26  # which components of the output rotor C_F* are not 0: FRAME_*
C_YAW_W, C_YAW_Z = 27, 28  # rotor (w, 0, 0, z) about NWU up from x-north to yaw 0 of the output
C_HARD = 29  # forgetting rate of the hard-iron fit, 1/s (0: no estimate)
C_BIAS_LP = 30  # 1 / time constant of the corrections the bias in motion is learned through, 1/s
C_SCALED = 31  # 1 when a full scale (C_GYR_RANGE, C_ACC_RANGE) is finite: saturation can happen
NCOEF = 32

#: |acc| and |mag| outside [1/PLAUSIBLE, PLAUSIBLE] times their reference are not measurements
#: of gravity or of the earth field (free fall, a shock, a magnet on the sensor, a glitch).
PLAUSIBLE = 8.0

#: The fast renormalisation takes one Newton step from 1 while | |q|² − 1 | is below this.
RENORM_NEWTON = 0.0625

#: |acc| up to this many times the gravity reference feeds the earth-frame low-pass (beyond it, a
#: glitch rather than a reading).
FEED_PLAUSIBLE = 32.0

#: The first magnetic reference is the first field that stays steady this long, s.
MAG_FIRST_S = 5.0

#: 1 / time constant with which the candidate field follows a steady field, 1/s.
MAG_CANDIDATE_LP = 1.0

#: The heading gate on the acceleration (``acc_tol``) never falls below this.
HEADING_ACC_FLOOR = 0.25
#: A measured up of :func:`up_arc` within about 0.08° of pointing down has no shortest arc.
SWING_EPS = 1e-6

#: The hard-iron fit takes one field reading per this interval, s (10 Hz): the hard iron is
#: constant and each reading is an equation of its own (no derivative), so more readings add
#: little; the thresholds on the fit's variance scale with it (``HARD_IRON_EXCITED``), so the
#: decisions do not depend on it (0.02 s and 0.05 s gave the same accuracy on BROAD, calibrated
#: and uncalibrated, at 2–5× the cost).
HARD_IRON_PERIOD = 0.1

#: The separate corrections run once per this interval, s (50 Hz; every sample at lower rates):
#: the gyro integrates every sample and the acc's earth-frame low-pass takes every sample, so
#: nothing is aliased that the corrections read from it. The corrections act over time constants
#: of seconds, and their weights are those of all the samples since they last ran (1 − Π(1 − k)),
#: so their effect on the attitude does not depend on the rate; the heading reads the mean of the
#: fields since then (summed in the frame of the prediction), so its noise is that of a correction
#: every sample. The bias in motion, the magnetic gates and the hard-iron fit run with them. At
#: 286 Hz this is one sample in six; the other five run the prediction, the low-pass, rest
#: detection and the sum of the fields.
CORRECTION_PERIOD = 0.02

#: Prior variance of the hard-iron fit's parameters, in units of the first field norm (squared).
HARD_IRON_P0 = 1.0

#: The norm spreads that decide whether the hard-iron estimate is applied are averaged over about
#: this much rotation, rad (only rotation tells a hard iron from the earth field: the averages
#: stand still while the sensor does).
HARD_IRON_SPREAD_RAD = 12.0

#: The hard-iron estimate is applied once the variance of the offset along two principal
#: directions is below this many fit intervals (in seconds) times the first field norm squared
#: (complete, ``st[S_HOK]`` 2, once that of each component is) …
HARD_IRON_EXCITED = 3.0

#: … the sensor has turned by this much since the estimate was last switched, rad (the first
#: moments of a new field, e.g. a magnet just attached, do not decide) …
HARD_IRON_MIN_TURN = 6.283185307179586

#: … and dropped when the corrected norm's spread grows past this fraction of the raw one's.
HARD_IRON_KEEP = 0.8

#: Only a raw norm that varies by more than this fraction of the field (rms) is corrected: a
#: calibrated magnetometer's norm varies by its noise, a percent or so, and indoors by a few
#: percent more as the field changes from place to place; it is left alone.
HARD_IRON_MIN_SPREAD = 0.04

# per-sample flags
FLAG_GYR_INVALID = 1  # non-finite gyro: the state was held
FLAG_ACC_INVALID = 2  # non-finite or zero acc: no correction (gyro-only prediction)
FLAG_MAG_INVALID = 4  # unusable mag (non-finite, zero, parallel to acc): inclination only
FLAG_INITIALIZED = 8  # the state was (re)initialised from this sample's measurement
FLAG_UNINITIALIZED = 16  # no valid measurement yet: the output is NaN
FLAG_REST = 32  # rest detected: the gyro bias was updated from the gyro reading
FLAG_GAP = 64  # the time step exceeded the gap threshold: re-initialised from the measurement
FLAG_SATURATED = 128  # a gyro or acc component reached its full scale (acc: no correction)
FLAGS_INVALID = (FLAG_GYR_INVALID | FLAG_ACC_INVALID | FLAG_MAG_INVALID | FLAG_UNINITIALIZED
                 | FLAG_SATURATED)

ROTOR_FIRST, ROTOR_THIRD, ROTOR_EXACT = 1, 3, 0

# The structural switches of a configuration (which inverse square root, which gyro rotor,
# which corrections run) as the bits of one integer. The kernels read them through
# isqrt_of / rotor_of / switch: from the coefficients when SPEC is -1 (the generic build, which
# serves every configuration, the pure-Python twin and the operation counts), or from SPEC
# itself in a build for one combination (_jit.specialize(fn, dtype, {"SPEC": spec_of(cf)});
# fuse and RotorFilter make one for the presets' combinations), where they are compile-time
# constants and the code of every switched-off feature disappears.
SPEC = -1
SPEC_ISQRT = 3  # bits 0–1: _scalar.ISQRT_*
SPEC_ROTOR_SHIFT = 2  # bits 2–3: ROTOR_*
SPEC_STATEFUL = 16
SPEC_SPLIT = 32
SPEC_REST = 64
SPEC_BIAS_KI = 128
SPEC_ACC_LP = 256
SPEC_HARD = 512
SPEC_SCALED = 1024
#: coefficient → bit of the on/off switches (on when the coefficient is not 0)
SPEC_SWITCHES = {C_STATEFUL: SPEC_STATEFUL, C_SPLIT: SPEC_SPLIT, C_REST: SPEC_REST,
                 C_BIAS_KI: SPEC_BIAS_KI, C_ACC_LP: SPEC_ACC_LP, C_HARD: SPEC_HARD,
                 C_SCALED: SPEC_SCALED}

# the output rotor's non-zero components (cf[C_FRAME]): w (NWU), w and z (ENU), x (NED), any
FRAME_ANY, FRAME_W, FRAME_WZ, FRAME_X = 0, 1, 2, 3

# layout of the streaming filter's buffer (rotorfusion.RotorFilter), read by update_sample:
# a header, then BLOCK output rows of 4, one per sample, each handed out once
B_STATE = 0  # the state, NSTATE entries
B_CF_MAG = B_STATE + NSTATE  # the coefficients with a magnetometer, NCOEF entries
B_CF_NOMAG = B_CF_MAG + NCOEF  # and without (6-axis samples)
B_DT = B_CF_NOMAG + NCOEF  # the time step of the next sample, s
B_K = B_DT + 1  # its weights (k, kh)
B_NOMAG = B_K + 2  # three zeros: the unused mag row of a 6-axis sample
B_FLAGS = B_NOMAG + 3  # the last sample's flags, in the first byte of this entry
B_ROW = B_FLAGS + 1  # the next free output row
NBUF = B_ROW + 1  # header length; the rows follow
BLOCK = 256  # output rows per buffer
UPDATE_FULL = -4  # update_sample's answer when every row has been handed out


def spec_of(cf: np.ndarray) -> int:
    """The switches of the coefficient vector ``cf`` as a ``SPEC`` integer (``SPEC_*`` bits)."""
    spec = int(cf[C_ISQRT]) | int(cf[C_ROTOR]) << SPEC_ROTOR_SHIFT
    for index, bit in SPEC_SWITCHES.items():
        if cf[index] != 0:
            spec |= bit
    return spec


def frame_code(rotor: np.ndarray) -> int:
    """``FRAME_*`` of an output rotor (4,): which of its components are not 0."""
    fw, fx, fy, fz = (bool(v != 0) for v in rotor)
    nonzero = (fw, fx, fy, fz)
    return {(True, False, False, False): FRAME_W, (True, False, False, True): FRAME_WZ,
            (False, True, False, False): FRAME_X}.get(nonzero, FRAME_ANY)


@kernel
def isqrt_of(cf):  # type: ignore[no-untyped-def]
    """The inverse square root of the configuration (``_scalar.ISQRT_*``)."""
    if SPEC < 0:
        return int(cf[C_ISQRT])
    return SPEC & SPEC_ISQRT


@kernel
def rotor_of(cf):  # type: ignore[no-untyped-def]
    """The gyro rotor of the configuration (``ROTOR_*``)."""
    if SPEC < 0:
        return int(cf[C_ROTOR])
    return (SPEC >> SPEC_ROTOR_SHIFT) & 3


@kernel
def switch(cf, index):  # type: ignore[no-untyped-def]
    """Whether the feature of coefficient ``index`` (a key of ``SPEC_SWITCHES``) is on."""
    if SPEC < 0:
        return cf[index] != ZERO
    if index == C_STATEFUL:
        return (SPEC & SPEC_STATEFUL) != 0
    if index == C_SPLIT:
        return (SPEC & SPEC_SPLIT) != 0
    if index == C_REST:
        return (SPEC & SPEC_REST) != 0
    if index == C_BIAS_KI:
        return (SPEC & SPEC_BIAS_KI) != 0
    if index == C_HARD:
        return (SPEC & SPEC_HARD) != 0
    if index == C_SCALED:
        return (SPEC & SPEC_SCALED) != 0
    return (SPEC & SPEC_ACC_LP) != 0


@kernel
def below_scale(x, y, z, full_scale):  # type: ignore[no-untyped-def]
    """Whether ``|x|, |y|, |z|`` are all below ``full_scale``, in one test that is sufficient.

    ``x² + y² + z² < full_scale²`` implies it component by component, also after rounding:
    ``|x| >= s`` gives ``fl(x·x) >= fl(s·s)`` (rounding is monotone) and adding squares never
    lowers a rounded sum; a non-finite component fails. A False answer proves nothing, so the
    caller then checks one by one. Without a finite full scale (``cf[C_SCALED]`` 0, as in the
    presets) the callers skip it: a finite reading is below an infinite scale.
    """
    return x * x + y * y + z * z < full_scale * full_scale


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
def west_in_sensor(qw, qx, qy, qz):  # type: ignore[no-untyped-def]
    """NWU west (y axis) in sensor coordinates: the second row of the rotation matrix of q."""
    return (
        (qx * qy + qw * qz) * TWO,
        ONE - (qx * qx + qz * qz) * TWO,
        (qy * qz - qw * qx) * TWO,
    )


@kernel
def up_in_sensor(qw, qx, qy, qz):  # type: ignore[no-untyped-def]
    """NWU up (z axis) in sensor coordinates: the last row of the rotation matrix of q."""
    return (
        (qx * qz - qw * qy) * TWO,
        (qy * qz + qw * qx) * TWO,
        ONE - (qx * qx + qy * qy) * TWO,
    )


@kernel
def gate(deviation, inverse_tolerance):  # type: ignore[no-untyped-def]
    """``1 − |deviation| / tolerance`` clipped to [0, 1], from ``1 / tolerance`` (a ``C_*_ITOL``
    coefficient): always 1 for a finite deviation when that is 0 (no gate)."""
    g = ONE - abs(deviation) * inverse_tolerance
    return g if g > ZERO else ZERO


@kernel
def error_vector(pw, px, py, pz, sw, sx, sy, sz):  # type: ignore[no-untyped-def]
    """Vector part of p* ⊗ s: half the small rotation from p to s, in sensor coordinates."""
    _, ex, ey, ez = _scalar.qmul(pw, -px, -py, -pz, sw, sx, sy, sz)
    return ex, ey, ez


@kernel
def up_arc(en, ew, eu, fn, isqrt):  # type: ignore[no-untyped-def]
    """The shortest arc ``c = (w, x, y, 0)`` from the NWU vector ``(en, ew, eu)`` of norm ``fn`` to
    up, ``(fn + eu, ew, −en, 0) / √(2 fn (fn + eu))``, and whether it exists (a vector, not
    pointing down); the identity when it does not.

    With ``(en, ew, eu)`` a measured up seen from the prediction ``p``, ``c ⊗ p`` is ``p`` turned
    about an earth-horizontal axis until that up points up: it differs from ``p`` only in
    inclination, with no twist about the vertical. (The TRIAD rotor of the vector with p's north
    as second vector twists by the square of the tilt it corrects; a pull of a fraction of it each
    sample towards a low-pass swinging by ±20° under seconds of 10 g accumulated that twist into
    the heading.) ``w > 0``, so ``c ⊗ p`` is already stateful against ``p``: ``⟨c ⊗ p, p⟩ = w``.
    """
    cw = fn + eu
    n2 = TWO * fn * cw
    if not (fn > ZERO and cw > SWING_EPS * fn and np.isfinite(n2)):
        return ONE + ZERO * fn, ZERO * fn, ZERO * fn, False
    if isqrt != _scalar.ISQRT_EXACT and not (_scalar.F32_MIN < n2 < _scalar.F32_MAX):
        return ONE + ZERO * fn, ZERO * fn, ZERO * fn, False  # the bit trick's range
    n = _scalar.inv_sqrt(n2, isqrt)
    return cw * n, ew * n, -en * n, True


@kernel
def heading_arc(hn, hw, m2, isqrt):  # type: ignore[no-untyped-def]
    """The turn ``d = (w, 0, 0, z)`` about NWU up that takes the field's horizontal part
    ``(hn, hw)`` (north and west, seen from the prediction ``p``) to north, and whether it exists.

    ``d ⊗ p`` is the TRIAD rotor of eqs. (5)–(10) with p's up as first vector and the field
    ``m`` (``|m|² = m2``) as second (:func:`triad_rotor`): the same up, north along the field's
    horizontal part; it differs from ``p`` only in heading. ``d`` is the shortest arc
    ``(h + hn, 0, 0, −hw) / √(2 h (h + hn))`` with ``h = |(hn, hw)|``, ``w ≥ 0`` (so ``d ⊗ p`` is
    stateful against ``p``), and ``h + hn`` formed as ``hw² / (h − hn)`` where it would cancel.
    Like TRIAD it rejects a field within ``PARALLEL_EPS`` of the vertical (``h² ≤ PARALLEL_EPS
    m2``) and, with a fast inverse square root, squares outside float32's normal range.
    """
    h2 = hn * hn + hw * hw
    if isqrt == _scalar.ISQRT_EXACT:
        if not (h2 > PARALLEL_EPS * m2 and np.isfinite(h2)):
            return ONE, ZERO, False
        h = np.sqrt(h2)
    else:  # (no square root but the fast inverse one)
        if not (_scalar.F32_MIN < h2 < _scalar.F32_MAX and h2 > PARALLEL_EPS * m2):
            return ONE, ZERO, False
        h = h2 * _scalar.inv_sqrt(h2, isqrt)
    dw = h + hn if hn >= ZERO else hw * hw / (h - hn)
    n2 = TWO * h * dw
    if not n2 > _scalar.F32_MIN:  # the field points south: a half turn
        return ZERO, -ONE if hw > ZERO else ONE, True
    n = _scalar.inv_sqrt(n2, isqrt)
    return dw * n, -hw * n, True


@kernel
def detect_rest(st, cf, gx, gy, gz, ax, ay, az, dt):  # type: ignore[no-untyped-def]
    """Update the rest detector; True when the sensor has been still for long enough.

    Still means: the gyro and the acc stay within the thresholds of their low-passed values,
    and the low-passed gyro itself is a plausible offset (a faster steady rotation is not rest).
    """
    k = dt * cf[C_REST_LP]
    if k > ONE:
        k = ONE
    if st[S_ALX] == ZERO and st[S_ALY] == ZERO and st[S_ALZ] == ZERO:
        k = ONE  # the first sample: the low-passes start there, so a still start is seen at once
    st[S_GLX] += k * (gx - st[S_GLX])
    st[S_GLY] += k * (gy - st[S_GLY])
    st[S_GLZ] += k * (gz - st[S_GLZ])
    st[S_ALX] += k * (ax - st[S_ALX])
    st[S_ALY] += k * (ay - st[S_ALY])
    st[S_ALZ] += k * (az - st[S_ALZ])
    dgx, dgy, dgz = gx - st[S_GLX], gy - st[S_GLY], gz - st[S_GLZ]
    dax, day, daz = ax - st[S_ALX], ay - st[S_ALY], az - st[S_ALZ]
    still = (dgx * dgx + dgy * dgy + dgz * dgz < cf[C_REST_GYR2]
             and abs(st[S_GLX]) < cf[C_BIAS_CLIP] and abs(st[S_GLY]) < cf[C_BIAS_CLIP]
             and abs(st[S_GLZ]) < cf[C_BIAS_CLIP]
             and dax * dax + day * day + daz * daz < cf[C_REST_ACC2])
    if still:
        st[S_REST_T] += dt
    else:
        st[S_REST_T] = ZERO
    return st[S_REST_T] >= cf[C_REST_MIN_T]


@kernel
def clip_bias(st, cf):  # type: ignore[no-untyped-def]
    """Clamp each axis of the bias estimate to ``±cf[C_BIAS_CLIP]`` (a gyro's zero-rate offset is
    specified per axis)."""
    lim = cf[C_BIAS_CLIP]
    if st[S_BX] > lim:
        st[S_BX] = lim
    elif st[S_BX] < -lim:
        st[S_BX] = -lim
    if st[S_BY] > lim:
        st[S_BY] = lim
    elif st[S_BY] < -lim:
        st[S_BY] = -lim
    if st[S_BZ] > lim:
        st[S_BZ] = lim
    elif st[S_BZ] < -lim:
        st[S_BZ] = -lim


@kernel
def bias_gain(st, cf, seen):  # type: ignore[no-untyped-def]
    """The integral gain of the bias estimate in motion, 1/s², after ``seen`` more seconds of
    evidence.

    The residual ``e`` of corrections with time constant ``τ = 1/cf[C_BIAS_LP]`` measures a
    bias error ``δb ≈ 2e/τ``. A running mean of that measurement over the time ``T`` it has
    been observed has the gain ``1/T`` on it, i.e. ``1/(τ T)`` on ``2e``: large at first, so
    that the estimate converges in seconds, then smaller as the mean averages over more. ``T``
    counts evidence, not time: the caller passes the time since the last call times the
    largest gate on the residuals (a correction the gates half trust enters the residual at
    half weight, and a mean that counted it as a whole second would learn at half its rate for
    as long as the gates stay low: vibration, a linear acceleration that does not end). It
    starts at ``1/(4τ²)`` (``T = 4τ``: the loop of correction and integral critically damped)
    and ends at ``cf[C_BIAS_KI]`` (``1/bias_tau_motion²``), where it stays; a rest, which
    measures the bias directly, settles it at once (``st[S_BN] = −1``).
    """
    n = st[S_BN]
    lp = cf[C_BIAS_LP]
    if n < ZERO or lp == ZERO:
        return cf[C_BIAS_KI]
    n0 = TWO * TWO / (lp * lp)
    if n < n0:
        n = n0
    if n * cf[C_BIAS_KI] >= ONE:
        st[S_BN] = -ONE
        return cf[C_BIAS_KI]
    st[S_BN] = n + seen / lp
    return ONE / n


@kernel
def restart_acc_lowpass(st):  # type: ignore[no-untyped-def]
    """The earth-frame acc low-pass ``f = t + m`` started at gravity: ``t`` straight up with the
    reference norm, no memory of corrections ``m``, and ``t``'s low-passed vertical at g."""
    st[S_AEX], st[S_AEY], st[S_AEZ] = ZERO, ZERO, st[S_GNORM]
    st[S_AMX], st[S_AMY], st[S_AMZ] = ZERO, ZERO, ZERO
    st[S_AVL] = st[S_GNORM]


@kernel
def step(st, cf, gx, gy, gz, ax, ay, az, mx, my, mz, dt, k, kh):  # type: ignore[no-untyped-def]
    """Advance the state ``st`` (in place) by one sample; returns the sample's flags.

    ``k = 1 − α`` is the weight of the measured rotor (eq. 16); with separate corrections
    (``cf[C_SPLIT]``) ``k`` weighs the inclination rotor and ``kh`` the heading rotor.
    """
    flags = 0
    qw, qx, qy, qz = st[S_QW], st[S_QX], st[S_QY], st[S_QZ]
    init = st[S_INIT] != ZERO
    isqrt = isqrt_of(cf)
    split = switch(cf, C_SPLIT)
    if init and dt > cf[C_GAP]:  # do not integrate across a gap: start again from the measurement
        init = False
        st[S_INIT] = ZERO  # also when this sample is unusable: the next valid one starts again
        flags |= FLAG_GAP
    # 1. gyro rotor from the bias-corrected rate, eqs. (11)–(12)
    hdt = HALF * dt
    hx = (gx - st[S_BX]) * hdt
    hy = (gy - st[S_BY]) * hdt
    hz = (gz - st[S_BZ]) * hdt
    h2 = hx * hx + hy * hy + hz * hz
    # The usual sample passes one test: a turn under 2 rad in the step implies a finite gyro
    # (and below_scale the full scale). Any other sample takes the checks one by one, with the
    # same outcome.
    if not (init and h2 < ONE and (not switch(cf, C_SCALED)
                                   or below_scale(gx, gy, gz, cf[C_GYR_RANGE]))):
        if not (np.isfinite(gx) and np.isfinite(gy) and np.isfinite(gz)):
            return flags | FLAG_GYR_INVALID | (0 if init else FLAG_UNINITIALIZED)  # hold
        if abs(gx) >= cf[C_GYR_RANGE] or abs(gy) >= cf[C_GYR_RANGE] or abs(gz) >= cf[C_GYR_RANGE]:
            flags |= FLAG_SATURATED  # integrated as read: the best there is, but flagged
        if init and not h2 < ONE:  # over 2 rad in one step: not a rotation rate
            return flags | FLAG_GYR_INVALID  # hold the state
    if init:
        rw, rx, ry, rz = gyro_rotor(hx, hy, hz, rotor_of(cf))
        # 2. prediction p = q ⊗ q_ω: body-frame rates act on the right (eq. (14) corrected)
        qw, qx, qy, qz = _scalar.qmul(qw, qx, qy, qz, rw, rx, ry, rz)
    na = ax * ax + ay * ay + az * az
    g2 = st[S_GNORM] * st[S_GNORM]
    # plausible against the reference norm (below) implies finite, not zero and plausible for
    # the low-pass too (PLAUSIBLE < FEED_PLAUSIBLE); with below_scale, the usual sample passes
    # in one test
    if (g2 < PLAUSIBLE * PLAUSIBLE * na and na < PLAUSIBLE * PLAUSIBLE * g2
            and (not switch(cf, C_SCALED) or below_scale(ax, ay, az, cf[C_ACC_RANGE]))):
        acc_ok = True
        acc_finite = True
        acc_feed = True
        st[S_AREJ_T] = ZERO
    else:
        acc_ok = np.isfinite(na) and na > ZERO
        acc_finite = acc_ok
        if acc_ok and st[S_GNORM] == ZERO:  # no reference yet (e.g. started from q0): this one
            st[S_GNORM] = np.sqrt(na)
            restart_acc_lowpass(st)
        # plausible for the earth-frame low-pass: anything an accelerometer can really read
        acc_feed = acc_ok and na < FEED_PLAUSIBLE * FEED_PLAUSIBLE * st[S_GNORM] * st[S_GNORM]
        if acc_ok:  # plausible against the reference norm
            g2 = st[S_GNORM] * st[S_GNORM]
            acc_ok = g2 < PLAUSIBLE * PLAUSIBLE * na and na < PLAUSIBLE * PLAUSIBLE * g2
            if acc_ok:
                st[S_AREJ_T] = ZERO
            else:
                st[S_AREJ_T] += dt
                if st[S_AREJ_T] > REFERENCE_RESET_S and st[S_REST_SEEN] == ZERO:
                    st[S_GNORM] = np.sqrt(na)
                    st[S_AREJ_T] = ZERO
        if (abs(ax) >= cf[C_ACC_RANGE] or abs(ay) >= cf[C_ACC_RANGE]
                or abs(az) >= cf[C_ACC_RANGE]):
            flags |= FLAG_SATURATED
            acc_ok = False
            acc_feed = False
    nm = mx * mx + my * my + mz * mz
    mag_ok = False
    if cf[C_HAS_MAG] != ZERO:
        m2 = st[S_MNORM] * st[S_MNORM]
        if m2 < PLAUSIBLE * PLAUSIBLE * nm and nm < PLAUSIBLE * PLAUSIBLE * m2:
            mag_ok = True  # plausible against the reference: also finite and not zero
        else:
            mag_ok = np.isfinite(nm) and nm > ZERO
            if mag_ok and st[S_MNORM] == ZERO and acc_ok:
                st[S_MNORM] = np.sqrt(nm)
                st[S_MDIP] = (ax * mx + ay * my + az * mz) / (st[S_GNORM] * st[S_MNORM])
            if mag_ok:
                m2 = st[S_MNORM] * st[S_MNORM]
                mag_ok = m2 < PLAUSIBLE * PLAUSIBLE * nm and nm < PLAUSIBLE * PLAUSIBLE * m2
                if not mag_ok:
                    st[S_MREJ_T] += dt
                    if st[S_MREJ_T] > REFERENCE_RESET_S:
                        st[S_MNORM] = np.sqrt(nm)
                        st[S_MREJ_T] = ZERO
    if not acc_ok:
        flags |= FLAG_ACC_INVALID
    if acc_ok and switch(cf, C_REST):
        if detect_rest(st, cf, gx, gy, gz, ax, ay, az, dt):
            flags |= FLAG_REST
            # the mean of the rest so far, until that is longer than the update's time constant
            # (a short first rest, e.g. before a burst of motion, already gives the bias)
            tr = st[S_REST_T] - cf[C_REST_MIN_T] + dt
            kb = dt / tr if tr * cf[C_BIAS_REST] < ONE else dt * cf[C_BIAS_REST]
            st[S_BX] += kb * (st[S_GLX] - st[S_BX])
            st[S_BY] += kb * (st[S_GLY] - st[S_BY])
            st[S_BZ] += kb * (st[S_GLZ] - st[S_BZ])
            clip_bias(st, cf)
            st[S_GNORM] += kb * (np.sqrt(ax * ax + ay * ay + az * az) - st[S_GNORM])
            st[S_REST_SEEN] = ONE
            st[S_BN] = -ONE  # measured at rest: the bias in motion only follows it slowly
    # 3. the measured rotor, eqs. (5)–(10)
    ok = False
    sw, sx, sy, sz = ONE, ZERO, ZERO, ZERO
    if acc_ok and (not init or not split):
        if mag_ok:
            sw, sx, sy, sz, ok = dcm_nwu(ax, ay, az, mx, my, mz, isqrt)
        if not ok:
            if cf[C_HAS_MAG] != ZERO:
                flags |= FLAG_MAG_INVALID
            # inclination only: the heading of the prediction stands in for the magnetometer
            # (before the first orientation: sensor x to north, turned below to yaw 0)
            if init:
                vx, vy, vz = north_in_sensor(qw, qx, qy, qz)
            else:
                vx, vy, vz = ONE, ZERO, ZERO
            sw, sx, sy, sz, ok = dcm_nwu(ax, ay, az, vx, vy, vz, isqrt)
            if not ok:  # acc along the stand-in (only possible before initialisation)
                sw, sx, sy, sz, ok = dcm_nwu(ax, ay, az, ZERO, ONE, ZERO, isqrt)
            if ok and not init:  # the first orientation has yaw 0 in the output frame
                sw, sx, sy, sz = _scalar.qmul(cf[C_YAW_W], ZERO, ZERO, cf[C_YAW_Z],
                                              sw, sx, sy, sz)
    if not init:
        if not ok:
            return flags | FLAG_UNINITIALIZED
        if sw < ZERO:  # start on the w >= 0 hemisphere; the stateful rotor keeps it continuous
            sw, sx, sy, sz = -sw, -sx, -sy, -sz
        qw, qx, qy, qz = sw, sx, sy, sz
        flags |= FLAG_INITIALIZED
        if switch(cf, C_HARD) and st[S_HS] != ZERO:  # G lost track across the gap
            hard_iron_restart(st)
        st[S_GNORM] = np.sqrt(ax * ax + ay * ay + az * az)
        restart_acc_lowpass(st)
        if split:  # the corrections start as the mean of the first samples
            st[S_NI] = ONE
            st[S_NH] = ONE
            st[S_MEN] = st[S_MEW] = st[S_MEU] = st[S_MEK] = ZERO  # (fields of another frame)
            st[S_HLW] = st[S_HLX] = st[S_HLY] = st[S_HLZ] = ZERO
        if mag_ok and st[S_MREF] == ZERO:
            st[S_MNORM] = np.sqrt(mx * mx + my * my + mz * mz)
            st[S_MDIP] = (ax * mx + ay * my + az * mz) / (st[S_GNORM] * st[S_MNORM])
    elif not split:
        if ok:
            if switch(cf, C_STATEFUL):  # eqs. (3)–(4) against the prediction (Fig. 5)
                sw, sx, sy, sz = stateful_scalar(sw, sx, sy, sz, qw, qx, qy, qz)
            if switch(cf, C_BIAS_KI):
                ex, ey, ez = error_vector(qw, qx, qy, qz, sw, sx, sy, sz)
                kb = TWO * dt * bias_gain(st, cf, dt)
                st[S_BX] -= kb * ex
                st[S_BY] -= kb * ey
                st[S_BZ] -= kb * ez
                clip_bias(st, cf)
            a = ONE - k  # eq. (16): α p + (1 − α) s
            qw = a * qw + k * sw
            qx = a * qx + k * sx
            qy = a * qy + k * sy
            qz = a * qz + k * sz
    elif acc_finite:
        qw, qx, qy, qz = split_correction(st, cf, qw, qx, qy, qz, ax, ay, az,
                                          mx, my, mz, acc_ok, acc_feed, mag_ok, dt, k, kh, isqrt)
        if st[S_GATE_H] < ZERO:  # the heading rotor could not be formed
            st[S_GATE_H] = ZERO
            if cf[C_HAS_MAG] != ZERO:
                flags |= FLAG_MAG_INVALID
    # 4. renormalise every step (without it |q| decays and eq. (19) returns NaN). |q|² is within
    # a few 1e-3 of 1 here, so the fast modes take one Newton step from the guess 1 — still
    # multiply–add, and accurate to O((|q|² − 1)²) instead of the bit trick's 1.8e-3 bias. The
    # filter's own norms see unit rotors and sensor-range vectors, so they keep this fast form;
    # quaternion.normalize is the one that holds for every finite magnitude
    n2 = qw * qw + qx * qx + qy * qy + qz * qz
    if isqrt == _scalar.ISQRT_EXACT:
        n = ONE / np.sqrt(n2)
    elif abs(n2 - ONE) < RENORM_NEWTON:
        n = ONE_HALF - HALF * n2
    else:  # far from unit (only after a glitch): the bit trick works at any magnitude
        n = _scalar.inv_sqrt(n2, isqrt)
    st[S_QW], st[S_QX], st[S_QY], st[S_QZ] = qw * n, qx * n, qy * n, qz * n
    st[S_INIT] = ONE
    return flags


@kernel
def startup_weight(st, index, k):  # type: ignore[no-untyped-def]
    """The weight of a correction during start-up: ``max(k, 1/n)`` at its n-th use, so that
    the first estimate is the mean of the first measurements; then ``k`` for ever."""
    n = st[index]
    if n == ZERO:
        return k
    nxt = n / (n + ONE)
    st[index] = nxt if nxt > k else ZERO
    return n if n > k else k


@kernel
def mag_gate(st, cf, mn, dip, dt):  # type: ignore[no-untyped-def]
    """The heading gate from the field's norm ``mn`` and dip sine ``dip``, in [0, 1].

    A candidate field follows where the field is now; it becomes the reference once it has
    been steady for ``MAG_FIRST_S`` (the first one: until then every field is trusted) or,
    while the reference is rejected, for ``cf[C_MAG_REJ_T]`` (a lasting change of the field,
    after which the heading converges again as at start-up).
    """
    tol_n, tol_d = cf[C_MAG_ITOL], cf[C_DIP_ITOL]
    if st[S_MCN] == ZERO:
        st[S_MCN], st[S_MCD], st[S_MCT] = mn, dip, ZERO
    elif (gate(mn / st[S_MCN] - ONE, tol_n) > ZERO and gate(dip - st[S_MCD], tol_d) > ZERO):
        kc = dt * MAG_CANDIDATE_LP
        st[S_MCN] += kc * (mn - st[S_MCN])
        st[S_MCD] += kc * (dip - st[S_MCD])
        st[S_MCT] += dt
    else:
        st[S_MCN], st[S_MCD], st[S_MCT] = mn, dip, ZERO
    if st[S_MREF] <= ZERO:  # no reference yet (0: at start, trust the field; -1: do not)
        g = ONE if st[S_MREF] == ZERO else ZERO
        if st[S_MCT] >= MAG_FIRST_S:
            if st[S_MREF] < ZERO:  # after a switch of the hard-iron estimate: converge again
                st[S_NH] = ONE
            st[S_MNORM], st[S_MDIP], st[S_MREF] = st[S_MCN], st[S_MCD], ONE
        return g
    g = gate(mn / st[S_MNORM] - ONE, tol_n) * gate(dip - st[S_MDIP], tol_d)
    if g > HALF:  # undisturbed: follow slow changes of the field
        km = dt * cf[C_MAG_REF_LP]
        st[S_MNORM] += km * (mn - st[S_MNORM])
        st[S_MDIP] += km * (dip - st[S_MDIP])
        st[S_MREJ_T] = ZERO
    else:
        st[S_MREJ_T] += dt
        if st[S_MREJ_T] >= cf[C_MAG_REJ_T] and st[S_MCT] >= cf[C_MAG_REJ_T]:
            st[S_MNORM], st[S_MDIP] = st[S_MCN], st[S_MCD]  # a lasting change: the new field
            st[S_MREJ_T] = ZERO
            st[S_NH] = ONE
    return g


@kernel
def hard_iron_frame(st, pw, px, py, pz):  # type: ignore[no-untyped-def]
    """Turn the hard-iron fit's gyro frame by the gyro's rotation since the corrections last ran:
    ``G ← G ⊗ r`` (renormalised), ``r = l* ⊗ p`` with ``l`` the attitude they left (``st[S_HL*]``)
    and ``p`` the prediction now: in between the state only follows the gyro, so ``r`` is the
    product of the steps' gyro rotors. Then ``l ← p``. Nothing while ``l`` is not known (0)."""
    lw, lx, ly, lz = st[S_HLW], st[S_HLX], st[S_HLY], st[S_HLZ]
    st[S_HLW], st[S_HLX], st[S_HLY], st[S_HLZ] = pw, px, py, pz
    if lw * lw + lx * lx + ly * ly + lz * lz < HALF:
        return
    rw, rx, ry, rz = _scalar.qmul(lw, -lx, -ly, -lz, pw, px, py, pz)
    gw, gx, gy, gz = _scalar.qmul(st[S_HGW], st[S_HGX], st[S_HGY], st[S_HGZ], rw, rx, ry, rz)
    s = ONE_HALF - HALF * (gw * gw + gx * gx + gy * gy + gz * gz)  # one Newton step from 1
    st[S_HGW], st[S_HGX], st[S_HGY], st[S_HGZ] = gw * s, gx * s, gy * s, gz * s
    st[S_HTURN] += TWO * np.sqrt(rx * rx + ry * ry + rz * rz)


@kernel
def hard_iron_restart(st):  # type: ignore[no-untyped-def]
    """Forget the field M of the hard-iron fit (keep h): after a gap G no longer matches it."""
    st[S_HP + 3] = st[S_HP + 4] = st[S_HP + 5] = ZERO  # h–M covariances
    st[S_HP + 8] = st[S_HP + 9] = st[S_HP + 10] = ZERO
    st[S_HP + 12] = st[S_HP + 13] = st[S_HP + 14] = ZERO
    st[S_HP + 15] = st[S_HP + 18] = st[S_HP + 20] = HARD_IRON_P0
    st[S_HP + 16] = st[S_HP + 17] = st[S_HP + 19] = ZERO
    st[S_HGW], st[S_HGX], st[S_HGY], st[S_HGZ] = ONE, ZERO, ZERO, ZERO
    st[S_HSEEN] = ZERO
    st[S_HMX] = ZERO  # M is learned again from the next field
    st[S_HMY] = ZERO
    st[S_HMZ] = ZERO


@kernel
def rls_axis(st, j, p0, p1, p2, p3, p4, p5, f3, f4, f5, y):  # type: ignore[no-untyped-def]
    """One scalar reading ``y = φ·θ`` into the hard-iron fit (unit weight); returns its residual.

    ``θ = st[S_HX:S_HX + 6]`` (h, then M), ``P = st[S_HP:S_HP + 21]`` (the upper triangle of
    the 6×6 matrix, row by row). The reading is one axis ``j`` (0, 1, 2) of ``m = h + Gᵀ M``, so
    ``φ = (e_j, f3, f4, f5)``: ``P φ`` is column ``j`` of P (its entries ``p0 … p5`` in
    ``st[S_HP:]``, the caller's constants) plus three products per row, instead of six. The
    forgetting is applied once per reading by :func:`hard_iron`.
    """
    k0 = st[S_HP + p0] + st[S_HP + 3] * f3 + st[S_HP + 4] * f4 + st[S_HP + 5] * f5
    k1 = st[S_HP + p1] + st[S_HP + 8] * f3 + st[S_HP + 9] * f4 + st[S_HP + 10] * f5
    k2 = st[S_HP + p2] + st[S_HP + 12] * f3 + st[S_HP + 13] * f4 + st[S_HP + 14] * f5
    k3 = st[S_HP + p3] + st[S_HP + 15] * f3 + st[S_HP + 16] * f4 + st[S_HP + 17] * f5
    k4 = st[S_HP + p4] + st[S_HP + 16] * f3 + st[S_HP + 18] * f4 + st[S_HP + 19] * f5
    k5 = st[S_HP + p5] + st[S_HP + 17] * f3 + st[S_HP + 19] * f4 + st[S_HP + 20] * f5
    kj = k0 if j == 0 else (k1 if j == 1 else k2)
    den = ONE + kj + f3 * k3 + f4 * k4 + f5 * k5
    if not den >= ONE:  # P lost its positive definiteness (rounding): leave the fit alone
        return ZERO
    err = y - (st[S_HX + j] + f3 * st[S_HX + 3] + f4 * st[S_HX + 4] + f5 * st[S_HX + 5])
    e = err / den
    st[S_HX + 0] += k0 * e
    st[S_HX + 1] += k1 * e
    st[S_HX + 2] += k2 * e
    st[S_HX + 3] += k3 * e
    st[S_HX + 4] += k4 * e
    st[S_HX + 5] += k5 * e
    idn = ONE / den
    ka = k0 * idn
    st[S_HP + 0] -= ka * k0
    st[S_HP + 1] -= ka * k1
    st[S_HP + 2] -= ka * k2
    st[S_HP + 3] -= ka * k3
    st[S_HP + 4] -= ka * k4
    st[S_HP + 5] -= ka * k5
    ka = k1 * idn
    st[S_HP + 6] -= ka * k1
    st[S_HP + 7] -= ka * k2
    st[S_HP + 8] -= ka * k3
    st[S_HP + 9] -= ka * k4
    st[S_HP + 10] -= ka * k5
    ka = k2 * idn
    st[S_HP + 11] -= ka * k2
    st[S_HP + 12] -= ka * k3
    st[S_HP + 13] -= ka * k4
    st[S_HP + 14] -= ka * k5
    ka = k3 * idn
    st[S_HP + 15] -= ka * k3
    st[S_HP + 16] -= ka * k4
    st[S_HP + 17] -= ka * k5
    ka = k4 * idn
    st[S_HP + 18] -= ka * k4
    st[S_HP + 19] -= ka * k5
    ka = k5 * idn
    st[S_HP + 20] -= ka * k5
    return err


@kernel
def hard_iron(st, cf, pw, px, py, pz, mx, my, mz):  # type: ignore[no-untyped-def]
    """The hard-iron fit's reading of one field sample, µT (the estimate applied: ``st[S_HOK]``),
    or its start at the first one.

    The caller (:func:`split_correction`) passes the first field sample after a run of the
    corrections has found ``HARD_IRON_PERIOD`` passed since the last reading (``st[S_HDT]``,
    ``st[S_HDUE]``): at 286 Hz the next sample, between two runs, where the reading adds to an
    update that only predicts; a run itself only where no sample comes between runs (50 Hz, a
    start-up). ``p`` is the prediction, to which the fit's gyro frame is turned first.

    A hard iron ``h`` is fixed in the sensor; the earth field ``M`` is fixed in a frame that the
    gyro follows. With ``G`` the attitude the bias-corrected gyro alone integrates
    (:func:`hard_iron_frame`), every reading is ``m = Gᵀ M + h``: three equations linear in
    ``θ = (h, M)`` (an isotropic scale only changes ``|M|``). Recursive least squares
    (:func:`rls_axis`, one reading per ``HARD_IRON_PERIOD``) with forgetting ``1 − dt·cf[C_HARD]``
    (not past the prior, so a long still spell cannot wind the matrix up), starting from
    ``h = 0``. Any rotation informs ``h`` across its axis, so a few seconds of ordinary motion fix
    it (a fit of the sphere ``|m − h| = r`` needs turns about several axes, and far longer); the
    gyro's drift over the fit's memory is its error. The estimate is applied once its variance is
    small in two directions (turns about one axis fix h across it; along it h stays at 0 and does
    not turn the heading while the sensor turns about that axis), the sensor has turned
    ``HARD_IRON_MIN_TURN`` since the last switch, the raw norm varies by more than
    ``HARD_IRON_MIN_SPREAD`` and the corrected norm by less than half as much (spreads averaged over
    the last ``HARD_IRON_SPREAD_RAD`` of rotation); it is dropped when the corrected norm's spread
    grows past ``HARD_IRON_KEEP`` of the raw one's. Each switch makes the heading learn its magnetic
    reference anew: at once from an estimate just applied (the fit has shown the corrected field
    steady), from the first steady field after a drop; so does the moment h is fixed in every
    direction (``st[S_HOK]`` 1 → 2: the hidden component may move it by a good part of the field).
    """
    if st[S_HS] == ZERO:  # first sample: the scale of the fit, h = 0, M = this field, G = 1
        st[S_HS] = np.sqrt(mx * mx + my * my + mz * mz)
        st[S_HP] = st[S_HP + 6] = st[S_HP + 11] = HARD_IRON_P0
        st[S_HP + 15] = st[S_HP + 18] = st[S_HP + 20] = HARD_IRON_P0
        st[S_HMX], st[S_HMY], st[S_HMZ] = mx / st[S_HS], my / st[S_HS], mz / st[S_HS]
        st[S_HMR] = ONE
        st[S_HGW] = ONE
        st[S_HLW], st[S_HLX], st[S_HLY], st[S_HLZ] = pw, px, py, pz  # (G turns from here on)
        return
    hard_iron_frame(st, pw, px, py, pz)
    sc = ONE / st[S_HS]
    x, y, z = mx * sc, my * sc, mz * sc
    if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
        return
    dth = st[S_HDT]
    st[S_HDT] = ZERO
    if st[S_HMX] == ZERO and st[S_HMY] == ZERO and st[S_HMZ] == ZERO:  # after a restart
        st[S_HMX], st[S_HMY], st[S_HMZ] = x - st[S_HX], y - st[S_HY], z - st[S_HZ]
        st[S_HGW], st[S_HGX], st[S_HGY], st[S_HGZ] = ONE, ZERO, ZERO, ZERO
    # forgetting, but no variance past the prior's (directions no motion excites stay bounded)
    if (st[S_HP] < HARD_IRON_P0 and st[S_HP + 6] < HARD_IRON_P0 and st[S_HP + 11] < HARD_IRON_P0
            and st[S_HP + 15] < HARD_IRON_P0 and st[S_HP + 18] < HARD_IRON_P0
            and st[S_HP + 20] < HARD_IRON_P0):
        il = ONE / (ONE - dth * cf[C_HARD])
        st[S_HP] *= il
        st[S_HP + 1] *= il
        st[S_HP + 2] *= il
        st[S_HP + 3] *= il
        st[S_HP + 4] *= il
        st[S_HP + 5] *= il
        st[S_HP + 6] *= il
        st[S_HP + 7] *= il
        st[S_HP + 8] *= il
        st[S_HP + 9] *= il
        st[S_HP + 10] *= il
        st[S_HP + 11] *= il
        st[S_HP + 12] *= il
        st[S_HP + 13] *= il
        st[S_HP + 14] *= il
        st[S_HP + 15] *= il
        st[S_HP + 16] *= il
        st[S_HP + 17] *= il
        st[S_HP + 18] *= il
        st[S_HP + 19] *= il
        st[S_HP + 20] *= il
    # G's rotation matrix, row by row (its columns are the sensor axes in the gyro frame)
    gw, gx, gy, gz = st[S_HGW], st[S_HGX], st[S_HGY], st[S_HGZ]
    r00, r01, r02 = north_in_sensor(gw, gx, gy, gz)
    r10, r11, r12 = west_in_sensor(gw, gx, gy, gz)
    r20, r21, r22 = up_in_sensor(gw, gx, gy, gz)
    rls_axis(st, 0, 0, 1, 2, 3, 4, 5, r00, r10, r20, x)  # (P's column j: see rls_axis)
    rls_axis(st, 1, 1, 6, 7, 8, 9, 10, r01, r11, r21, y)
    rls_axis(st, 2, 2, 7, 11, 12, 13, 14, r02, r12, r22, z)
    # is the corrected field steadier than the raw one? Compare the squared spreads of the norms
    # (|m − h| against |M|, |m| against its mean), averaged over the last turns: only rotation
    # tells a hard iron from the earth field, and a norm does not depend on when in a turn the
    # field was sampled nor on the drift of G (a residual of the model itself would: it grows
    # with a fast turn when the field lags the gyro, and with an unknown gyro bias)
    hx, hy, hz = st[S_HX], st[S_HY], st[S_HZ]
    ka = st[S_HTURN] * (ONE / HARD_IRON_SPREAD_RAD)
    if ka > ONE:
        ka = ONE
    raw = np.sqrt(x * x + y * y + z * z)
    st[S_HMR] += ka * (raw - st[S_HMR])
    dx, dy, dz = x - hx, y - hy, z - hz
    cor = np.sqrt(dx * dx + dy * dy + dz * dz)
    rad = np.sqrt(st[S_HMX] * st[S_HMX] + st[S_HMY] * st[S_HMY] + st[S_HMZ] * st[S_HMZ])  # |M|
    st[S_HVR] += ka * ((raw - st[S_HMR]) * (raw - st[S_HMR]) - st[S_HVR])
    st[S_HVC] += ka * ((cor - rad) * (cor - rad) - st[S_HVC])
    # applied once the motion seen fixes h (its variance small) and it makes the norm clearly
    # steadier; dropped when it no longer does
    pmax = HARD_IRON_EXCITED * dth
    # two directions of h fixed: a rotation about one axis shows h across it, and h along it
    # stays at the prior's 0 (taken up by M), where it does not turn the field's horizontal part
    # while the sensor turns about that axis. With λ1 ≤ λ2 ≤ λ3 the variances along the
    # principal directions of P's h block, c2 / trace ≈ λ1 + λ2 when λ3 is large (c2 the sum of
    # its principal 2×2 minors), and λ when all three are λ
    p00, p01, p02, p11, p12, p22 = (st[S_HP], st[S_HP + 1], st[S_HP + 2], st[S_HP + 6],
                                    st[S_HP + 7], st[S_HP + 11])
    c2 = p00 * p11 - p01 * p01 + p00 * p22 - p02 * p02 + p11 * p22 - p12 * p12
    excited = c2 < pmax * (p00 + p11 + p22)
    if st[S_HSEEN] < HARD_IRON_MIN_TURN:
        st[S_HSEEN] += st[S_HTURN]
        excited = False
    st[S_HTURN] = ZERO
    if st[S_HOK] == ZERO:
        use = ONE if (excited and st[S_HVC] < HALF * st[S_HVR]
                      and st[S_HVR] > HARD_IRON_MIN_SPREAD * HARD_IRON_MIN_SPREAD) else ZERO
    else:
        use = ONE if st[S_HVC] < HARD_IRON_KEEP * st[S_HVR] else ZERO
    # 2 once every direction of h is fixed too: the component the first axis hid may move the
    # estimate by a good part of the field then, a change of field like a switch
    if use != ZERO and (st[S_HOK] == TWO or (st[S_HP] < pmax and st[S_HP + 6] < pmax
                                             and st[S_HP + 11] < pmax)):
        use = TWO
    if use != st[S_HOK]:  # another field from now on: learn its reference, converge again
        st[S_HOK] = use
        st[S_HSEEN] = ZERO
        # re-learn the reference: an estimate just applied has shown the corrected field steady,
        # so it is trusted at once; after a drop no field is, until one has been steady
        st[S_MREF] = ZERO if use != ZERO else -ONE
        st[S_MCN] = ZERO
        st[S_MREJ_T] = ZERO
        st[S_NH] = ONE


@kernel
def split_correction(st, cf, pw, px, py, pz, ax, ay, az, mx, my, mz, acc_ok,
                     acc_feed, mag_ok, dt, k, kh, isqrt):  # type: ignore[no-untyped-def]
    """Separate, gated inclination and heading corrections: a three-way stateful blend.

    ``s_i = c ⊗ p`` (:func:`up_arc` of the acc seen from ``p``) differs from the prediction ``p``
    only in inclination and ``s_h = d ⊗ p`` (:func:`heading_arc`, the TRIAD rotor of p's up and the
    field) only in heading; both arcs have a non-negative scalar part, so both rotors are stateful
    against ``p`` (eq. (3): ``⟨c ⊗ p, p⟩ = c_w``), and eq. (16) with two measured rotors,
    ``q = p + g_i k (s_i − p) + g_h kh (s_h − p)``, is one product,
    ``q = (1 + g_i k (c − 1) + g_h kh (d − 1)) ⊗ p``. With the earth-frame low-pass ``c`` comes
    from the low-passed acc ``f``
    (kept as ``t + m``: the acc averaged in the frame the gyro follows and the corrections'
    memory; its tilt read as the one whose sine is the horizontal part over g) and ``g_i`` is 1
    (without it, ``g_i`` falls with ``| |acc| − g |``); ``g_h`` falls with the
    acceleration (to a floor), |mag| and the dip against their references. The corrections start
    as the mean of the first samples (:func:`startup_weight`); the field may first pass the
    hard-iron fit (:func:`hard_iron`). The residuals ``vec(p* ⊗ c ⊗ p)`` and ``vec(p* ⊗ d ⊗ p)``
    (the arcs' axes turned into sensor coordinates: half the small rotations) drive the gyro
    bias estimate in motion. The low-pass takes every sample; the rest runs once per
    ``CORRECTION_PERIOD`` (and every sample of a start-up) with the weights ``1 − Π(1 − k)`` of the
    samples since its last run, which on the other samples return ``p`` unchanged.
    """
    # the rows of the rotation matrix of p: north, west and up of the prediction in the sensor
    # frame (computed once for the rotor references and the earth-frame low-pass)
    vx, vy, vz = north_in_sensor(pw, px, py, pz)
    wx, wy, wz = west_in_sensor(pw, px, py, pz)
    ux, uy, uz = up_in_sensor(pw, px, py, pz)
    # the corrections run once per CORRECTION_PERIOD, with the weights of every sample since
    # they last ran; the low-pass takes every sample. During a start-up (the means of the first
    # samples, each of equal weight) they run every sample: every sample the inclination's, every
    # sample with a field the heading's
    st[S_CDT] += dt
    st[S_CKI] += k * (ONE - st[S_CKI])
    st[S_CKH] += kh * (ONE - st[S_CKH])
    correct = (st[S_NI] != ZERO or (st[S_NH] != ZERO and mag_ok)
               or st[S_CDT] + HALF * dt >= CORRECTION_PERIOD)
    tc = st[S_CDT]  # the time the corrections stand for, s
    if correct:
        k, kh = st[S_CKI], st[S_CKH]
        st[S_CDT] = st[S_CKI] = st[S_CKH] = ZERO
        ki = startup_weight(st, S_NI, k)
    else:
        ki = k
    starting = switch(cf, C_ACC_LP) and ki > k  # the inclination's start-up (see below)
    if switch(cf, C_ACC_LP):
        # low-pass the acc in the earth frame, where linear accelerations average out (every
        # reading an accelerometer can give is averaged, not only the plausible ones: the mean
        # of a linear acceleration is zero only over all of it), and use the filtered vector,
        # seen from the predicted sensor attitude, for the inclination
        if acc_feed:
            ka = dt * cf[C_ACC_LP]
            if starting and ki > ka:  # the mean of the first readings (only then: afterwards
                ka = ki  # ki is k, which would cap the low-pass's time constant at tau)
            st[S_AEX] += ka * (vx * ax + vy * ay + vz * az - st[S_AEX])
            st[S_AEY] += ka * (wx * ax + wy * ay + wz * az - st[S_AEY])
            st[S_AEZ] += ka * (ux * ax + uy * ay + uz * az - st[S_AEZ])
            st[S_AMX] -= ka * st[S_AMX]  # (f = t + m is the one low-pass: m decays with it)
            st[S_AMY] -= ka * st[S_AMY]
            st[S_AMZ] -= ka * st[S_AMZ]
    field = mag_ok and acc_ok  # a field the heading may use
    if field:
        # summed in the frame of p (its north, west and up components), where the field stands
        # still between the corrections: their heading reads the mean of every usable field
        # since they last ran, not one sample's noise (nor, where the sensor turns, a lagging
        # mean of the readings). The hard-iron estimate is applied as it stands
        cmx, cmy, cmz = mx, my, mz
        if switch(cf, C_HARD) and st[S_HOK] != ZERO:
            s0 = st[S_HS]
            cmx, cmy, cmz = mx - st[S_HX] * s0, my - st[S_HY] * s0, mz - st[S_HZ] * s0
        st[S_MEN] += vx * cmx + vy * cmy + vz * cmz
        st[S_MEW] += wx * cmx + wy * cmy + wz * cmz
        st[S_MEU] += ux * cmx + uy * cmy + uz * cmz
        st[S_MEK] += ONE
    if switch(cf, C_HARD):
        # the fit takes a reading once per HARD_IRON_PERIOD (the hard iron is constant and the
        # field moves only as fast as the sensor turns, so more readings cost time and add
        # little): in the first field sample after the run that finds it due (the run nearest
        # the period's end: a sum of steps that should reach it exactly may fall an ulp short),
        # which at 286 Hz is the next sample, between two runs; in a run only where none comes
        # between them. A run first turns the fit's gyro frame up to p, before it corrects
        if correct:
            if st[S_HS] != ZERO:
                hard_iron_frame(st, pw, px, py, pz)
            st[S_HDT] += tc
        if mag_ok and (st[S_HDUE] != ZERO or st[S_HS] == ZERO):  # (or its start)
            hard_iron(st, cf, pw, px, py, pz, mx, my, mz)
            st[S_HDUE] = ZERO
        elif correct and st[S_HDT] + HALF * tc >= HARD_IRON_PERIOD:
            st[S_HDUE] = ONE
    if not correct:  # only a sample without a usable field changes the heading gate (to none)
        if not field:
            st[S_GATE_H] = -ONE
        return pw, px, py, pz
    an = np.sqrt(ax * ax + ay * ay + az * az)
    if switch(cf, C_ACC_LP):
        en, ew, eu = st[S_AEX] + st[S_AMX], st[S_AEY] + st[S_AMY], st[S_AEZ] + st[S_AMZ]
        fx = vx * en + wx * ew + ux * eu  # f seen from p
        fy = vy * en + wy * ew + uy * eu
        fz = vz * en + wz * ew + uz * eu
        fn = np.sqrt(en * en + ew * ew + eu * eu)
        fen, few, feu = en, ew, eu  # (f in the frame of p, for the dip below)
        if st[S_NI] > ZERO:  # start-up: gravity is the norm of the mean, not of one sample
            st[S_GNORM] = fn
        gi = ONE
        fi = fn
        if not starting:
            # the tilt whose sine is f's horizontal part over g: a vertical linear acceleration
            # tells nothing of the tilt, but in f's direction it would scale the horizontal part
            # (a burst along a slanted axis makes both swing together, and their product a mean
            # tilt of degrees over seconds of 10 g)
            h2 = en * en + ew * ew
            v2 = st[S_GNORM] * st[S_GNORM] - h2
            if v2 > ZERO:
                eu = np.sqrt(v2) if eu >= ZERO else -np.sqrt(v2)
                fi = st[S_GNORM]
            else:  # (a horizontal part beyond g: a tilt of 90°)
                eu = ZERO
                fi = np.sqrt(h2)
    else:
        fx, fy, fz, fn = ax, ay, az, an
        gi = gate(an - st[S_GNORM], cf[C_ACC_ITOL]) if acc_ok else ZERO
        en = vx * ax + vy * ay + vz * az
        ew = wx * ax + wy * ay + wz * az
        eu = ux * ax + uy * ay + uz * az
        fen, few, feu = en, ew, eu
        fi = fn
    cw, cx, cy, ok = up_arc(en, ew, eu, fi, isqrt)  # the inclination rotor c ⊗ p
    # During start-up (the first tau seconds) the inclination is set to the low-pass's (weight
    # 1): the mean of the acc seen in the frame the gyro follows, as vqf starts. Afterwards the
    # low-pass f = t + m acts as if it stayed in the earth frame of the prediction: it still
    # holds a tilt the correction removed and asks for it again, an integral action that
    # cancels the drift of a gyro bias (a second-order loop, ζ = √(τ/τ_acc)/2 ≈ 0.4). See the
    # end of this function for why it is kept in two parts
    wi = gi * ki
    if starting:
        wi = ONE
    lw, lx, ly, lz = ONE, ZERO, ZERO, ZERO  # the blend's left factor L: q = L ⊗ p
    ex, ey, ez = ZERO, ZERO, ZERO  # the residuals the bias takes
    wb = ZERO  # the weight of the evidence they carry: the largest gate on them (bias_gain)
    if ok and gi > ZERO:
        lw += wi * (cw - ONE)
        lx = wi * cx
        ly = wi * cy
        if not switch(cf, C_ACC_LP):  # (with the low-pass the bias reads the raw acc, below)
            ex = gi * (cx * vx + cy * wx)  # p* ⊗ (0, cx, cy, 0) ⊗ p: c's axis in the sensor
            ey = gi * (cx * vy + cy * wy)
            ez = gi * (cx * vz + cy * wz)
            wb = gi
    else:
        gi = ZERO
    fx_lp, fy_lp, fz_lp = fx, fy, fz  # the low-passed acc in the sensor frame
    gh = -ONE  # "no heading rotor"
    if st[S_MEK] > ZERO and acc_ok:
        ik = ONE / st[S_MEK]  # the mean field since the last run, in the frame of p
        hn, hw, hu = st[S_MEN] * ik, st[S_MEW] * ik, st[S_MEU] * ik
        m2 = hn * hn + hw * hw + hu * hu
        mn = np.sqrt(m2)
        if mn > ZERO:
            # the dip against the low-passed acc, seen from the prediction: linear accelerations
            # average out there, and an error of the predicted inclination does not enter
            dip = (fen * hn + few * hw + feu * hu) / (fn * mn)
            # while the acc is far from g the predicted up may be off, and the heading rotor
            # with it (a tilt error δ turns the magnetic heading by about δ·tan(dip)): trust it
            # less, but never stop correcting the heading for long accelerations
            ga = gate(an - st[S_GNORM], cf[C_ACC_ITOL])
            if ga < HEADING_ACC_FLOOR:
                ga = HEADING_ACC_FLOOR
            gm = mag_gate(st, cf, mn, dip, tc)
            gh = ga * gm
            dw, dz, okh = heading_arc(hn, hw, m2, isqrt)
            if okh:
                wh = gh * kh
                if gm > HALF and st[S_NH] > ZERO:  # start-up: the mean of the fields gm accepts,
                    wh = gm * startup_weight(st, S_NH, kh)  # however far |acc| is from g
                # the bias takes the residual with gh²: a field the gates half trust (a magnet
                # coming near, a linear acceleration) moves the heading a little, but an error it
                # left in the bias would turn the heading for as long as the bias takes to recover.
                # Nor does it take it from a field that may still hold a hard iron (the fit has
                # not applied one, and the raw norm has not been seen steady through a turn): a
                # bent field turns the heading with the sensor's attitude, not with a bias
                gb = gh * gh
                if switch(cf, C_HARD) and st[S_HOK] == ZERO and not (
                        st[S_HSEEN] >= HARD_IRON_MIN_TURN
                        and st[S_HVR] < HARD_IRON_MIN_SPREAD * HARD_IRON_MIN_SPREAD):
                    gb = ZERO
                lw += wh * (dw - ONE)
                lz = wh * dz
                if gb > wb:
                    wb = gb
                gb *= dz  # p* ⊗ (0, 0, 0, dz) ⊗ p: d's axis, p's up, in the sensor
                ex += gb * ux
                ey += gb * uy
                ez += gb * uz
            else:
                gh = -ONE
    qw, qx, qy, qz = _scalar.qmul(lw, lx, ly, lz, pw, px, py, pz)
    if switch(cf, C_ACC_LP) and gi > ZERO:
        # t is turned with the inclination correction (it still reads t from the corrected
        # attitude: the acc averaged in the frame the gyro follows). A low-pass left in the earth
        # frame of the prediction instead takes in the acc as p, which the corrections swing,
        # rotates it: under seconds of 10 g that swing (a degree at the burst's frequency) times
        # the linear acceleration is a mean of tenths of m/s² — degrees of tilt, left in the
        # low-pass when the burst ends. Only its integral action is wanted: m ← m − (r − 1) t with
        # t's vertical (low-passed over tau, at most g) for t, that is the turn r gives gravity,
        # not the acceleration; along the vertical, which the inclination does not read, m takes
        # t's exact change (the norm of f, which the bias gate below compares, stays that of an
        # earth-frame low-pass). r = normalize((1 − wi) + wi c) is the pull's rotation of p
        # (q = p + wi (c ⊗ p − p)), (w, x, y, 0) like c: a turn about a horizontal axis
        rw, rx, ry = ONE - wi + wi * cw, wi * cx, wi * cy
        s = ONE_HALF - HALF * (rw * rw + rx * rx + ry * ry)  # (one Newton step from 1)
        rw, rx, ry = rw * s, rx * s, ry * s
        tn, tw, tu = st[S_AEX], st[S_AEY], st[S_AEZ]
        kx, ky, kz = ry * tu, -rx * tu, rx * tw - ry * tn  # t' = t + 2 rw (r × t) + 2 r × (r × t)
        st[S_AEX] = tn + TWO * (rw * kx + ry * kz)
        st[S_AEY] = tw + TWO * (rw * ky - rx * kz)
        st[S_AEZ] = tu + TWO * (rw * kz + rx * ky - ry * kx)
        if starting:
            st[S_AVL] = tu
        else:
            st[S_AVL] += tc * cf[C_BIAS_LP] * (tu - st[S_AVL])
            gv = st[S_AVL] if st[S_AVL] < st[S_GNORM] else st[S_GNORM]
            gv *= TWO * rw  # (r − 1) up = 2 rw (ry, −rx, 0) + 2 r × (r × up), the last vertical
            st[S_AMX] -= gv * ry
            st[S_AMY] += gv * rx
            st[S_AMZ] -= st[S_AEZ] - tu
    if switch(cf, C_BIAS_KI):
        if switch(cf, C_ACC_LP):
            # the bias integral needs the tilt error of *now* (Mahony's argument: then the drift
            # a bias error causes and the integral's push cancel in the error's energy, whatever
            # the rotation); the low-passed acc gives it late, and while the sensor turns its
            # direction in the sensor frame no longer matches the drift, so the estimate walked
            # away over hours. The raw acc gives it now, where it agrees with its low-pass
            # (elsewhere a linear acceleration, even one that hardly changes |acc|)
            if acc_ok:
                _, rx, ry, okr = up_arc(vx * ax + vy * ay + vz * az, wx * ax + wy * ay + wz * az,
                                        ux * ax + uy * ay + uz * az, an, isqrt)
                if okr:
                    dx, dy, dz = ax - fx_lp, ay - fy_lp, az - fz_lp
                    ga = gate(np.sqrt(dx * dx + dy * dy + dz * dz), cf[C_ACC_ITOL])
                    if ga > wb:
                        wb = ga
                    ex += ga * (rx * vx + ry * wx)  # (the arc's axis in the sensor, as above)
                    ey += ga * (rx * vy + ry * wy)
                    ez += ga * (rx * vz + ry * wz)
        # the earth-frame error follows the bias through the rotation, θ' ≈ R δb − θ/τ, so
        # θ ≈ τ Φ δb with Φ the low-pass of R over the corrections' time constant: a regression
        # of δb on θ, whose gradient Φᵀ θ is in phase with δb whatever the rotation. The part of
        # δb across a fast rotation averages out of Φ, so its late answer is not fed back (fed
        # back as it is, it made the estimate circle away under a steady rotation); in slow
        # motion Φ ≈ R and Φᵀ θ is the residual itself (v, w, u: the rows of p, as above).
        # (the bias moves with the corrections, from their residual over the time they stand for)
        if st[S_BN] == ZERO:  # the first use: Φ starts at the attitude
            st[S_BF + 0], st[S_BF + 1], st[S_BF + 2] = vx, vy, vz
            st[S_BF + 3], st[S_BF + 4], st[S_BF + 5] = wx, wy, wz
            st[S_BF + 6], st[S_BF + 7], st[S_BF + 8] = ux, uy, uz
        kf = tc * cf[C_BIAS_LP]
        if kf > ONE:
            kf = ONE
        st[S_BF + 0] += kf * (vx - st[S_BF + 0])
        st[S_BF + 1] += kf * (vy - st[S_BF + 1])
        st[S_BF + 2] += kf * (vz - st[S_BF + 2])
        st[S_BF + 3] += kf * (wx - st[S_BF + 3])
        st[S_BF + 4] += kf * (wy - st[S_BF + 4])
        st[S_BF + 5] += kf * (wz - st[S_BF + 5])
        st[S_BF + 6] += kf * (ux - st[S_BF + 6])
        st[S_BF + 7] += kf * (uy - st[S_BF + 7])
        st[S_BF + 8] += kf * (uz - st[S_BF + 8])
        en = tc * (vx * ex + vy * ey + vz * ez)  # the residual in the earth frame, R e, times tc
        ew = tc * (wx * ex + wy * ey + wz * ez)
        eu = tc * (ux * ex + uy * ey + uz * ez)
        ex = st[S_BF + 0] * en + st[S_BF + 3] * ew + st[S_BF + 6] * eu  # Φᵀ R e tc
        ey = st[S_BF + 1] * en + st[S_BF + 4] * ew + st[S_BF + 7] * eu
        ez = st[S_BF + 2] * en + st[S_BF + 5] * ew + st[S_BF + 8] * eu
        kb = TWO * bias_gain(st, cf, tc * wb)
        st[S_BX] -= kb * ex
        st[S_BY] -= kb * ey
        st[S_BZ] -= kb * ez
        clip_bias(st, cf)
    st[S_MEN] = st[S_MEW] = st[S_MEU] = st[S_MEK] = ZERO
    if switch(cf, C_HARD):  # (G turns from here at the next run; q is renormalised after)
        st[S_HLW], st[S_HLX], st[S_HLY], st[S_HLZ] = qw, qx, qy, qz
    st[S_GATE_I] = gi
    st[S_GATE_H] = gh if field else -ONE  # (this sample's flags: whether it had a usable field)
    return qw, qx, qy, qz


@kernel
def write_output(st, cf, flags, out_q, i):  # type: ignore[no-untyped-def]
    """out_q[i] = (NWU → frame) ⊗ q, or NaN before initialisation.

    The product keeps only the terms of the rotor's non-zero components (``cf[C_FRAME]``;
    NWU: w; ENU: w, z; NED: x): 4 to 8 multiplications instead of 16.
    """
    if flags & FLAG_UNINITIALIZED:
        out_q[i, 0] = out_q[i, 1] = out_q[i, 2] = out_q[i, 3] = np.nan
        return
    qw, qx, qy, qz = st[S_QW], st[S_QX], st[S_QY], st[S_QZ]
    frame = int(cf[C_FRAME])
    if frame == FRAME_W:
        fw = cf[C_FW]
        w, x, y, z = fw * qw, fw * qx, fw * qy, fw * qz
    elif frame == FRAME_WZ:
        fw, fz = cf[C_FW], cf[C_FZ]
        w, x, y, z = fw * qw - fz * qz, fw * qx - fz * qy, fw * qy + fz * qx, fw * qz + fz * qw
    elif frame == FRAME_X:
        fx = cf[C_FX]
        w, x, y, z = -(fx * qx), fx * qw, -(fx * qz), fx * qy
    else:
        w, x, y, z = _scalar.qmul(cf[C_FW], cf[C_FX], cf[C_FY], cf[C_FZ], qw, qx, qy, qz)
    out_q[i, 0], out_q[i, 1], out_q[i, 2], out_q[i, 3] = w, x, y, z


@kernel(inline=False)
def run(gyr, acc, mag, dt, k, cf, st, out_q, out_flags, out_bias, out_gate):  # type: ignore[no-untyped-def]
    """The batch loop: ``step`` over every sample.

    ``dt`` has one entry (constant) or one per sample, ``k`` one row ``(k, kh)`` or one per
    sample; ``mag`` has one row per sample or, when ``cf[C_HAS_MAG]`` is 0, any number of rows
    (unused). ``out_bias`` (N, 3) and ``out_gate`` (N, 2) receive the bias estimate and the
    inclination/heading gates when they have N rows (pass 0-row arrays to skip them).
    """
    n = gyr.shape[0]
    var_dt = dt.shape[0] > 1
    var_k = k.shape[0] > 1
    has_mag = cf[C_HAS_MAG] != ZERO
    diag = out_bias.shape[0] == n
    # the state and the coefficients live in stack copies during the loop (see stack_copy)
    state, cf = st, stack_copy(cf, NCOEF)
    st = stack_copy(state, NSTATE)
    for i in range(n):
        j = i if has_mag else 0
        ik = i if var_k else 0
        flags = step(st, cf, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1], acc[i, 2],
                     mag[j, 0], mag[j, 1], mag[j, 2], dt[i if var_dt else 0], k[ik, 0], k[ik, 1])
        out_flags[i] = flags
        write_output(st, cf, flags, out_q, i)
        if diag:
            out_bias[i, 0], out_bias[i, 1], out_bias[i, 2] = st[S_BX], st[S_BY], st[S_BZ]
            out_gate[i, 0], out_gate[i, 1] = st[S_GATE_I], st[S_GATE_H]
    state[:] = st


@kernel(inline=False, parallel=True)
def run_many(gyr, acc, mag, dt, k, cf, st, out_q, out_flags, out_bias, out_gate):  # type: ignore[no-untyped-def]
    """:func:`run` for S independent sensors, in parallel (one sensor per thread).

    ``gyr``, ``acc`` (S, N, 3); ``mag`` (S, N, 3), or (1, 1, 3) and unused without a
    magnetometer; ``dt`` (S or 1, N or 1) and ``k`` (S or 1, N or 1, 2): per sensor or shared,
    per sample or constant; ``st`` (S, NSTATE); the outputs have a leading axis S. Sensor ``s``
    runs the loop that :func:`run` runs on it alone (the same results to rounding: LLVM
    compiles that copy of the loop inside the parallel one, and may fuse a multiply–add
    differently).
    """
    # 1 for an array with a row per sensor, 0 for a shared one (index s * step)
    step_mag = 1 if mag.shape[0] > 1 else 0
    step_dt = 1 if dt.shape[0] > 1 else 0
    step_k = 1 if k.shape[0] > 1 else 0
    for s in numba.prange(gyr.shape[0]):
        run(gyr[s], acc[s], mag[s * step_mag], dt[s * step_dt], k[s * step_k], cf, st[s],
            out_q[s], out_flags[s], out_bias[s], out_gate[s])


@kernel
def update_core(buf, gx, gy, gz, ax, ay, az, mx, my, mz, c):  # type: ignore[no-untyped-def]
    """One sample on the streaming filter's buffer, coefficients at ``buf[c:]``: the row written."""
    row = int(buf[B_ROW])
    if row >= BLOCK:
        return UPDATE_FULL
    st = buf[B_STATE:B_STATE + NSTATE]
    cf = buf[c:c + NCOEF]
    flags = step(st, cf, gx, gy, gz, ax, ay, az, mx, my, mz, buf[B_DT], buf[B_K], buf[B_K + 1])
    write_output(st, cf, flags, buf[NBUF:].reshape(BLOCK, 4), row)
    buf[B_FLAGS:B_FLAGS + 1].view(np.uint8)[0] = flags
    buf[B_ROW] = row + 1
    return row


@kernel(inline=False)
def update_sample(buf, gyr, acc, mag):  # type: ignore[no-untyped-def]
    """One sample of :meth:`rotorfusion.RotorFilter.update`: the step of :func:`run`.

    ``buf`` is the filter's buffer (``B_*`` layout: state, both coefficient vectors, the time
    step and its weights, the flags, the output rows); ``gyr``, ``acc``, ``mag`` have 3
    entries (``mag`` 0 for a 6-axis sample, which then reads the zeros of ``B_NOMAG`` like
    the batch loop reads its zero row). Writes the orientation to the next free output row and
    returns that row; returns -1, -2, -3 when ``gyr``, ``acc``, ``mag`` has another length and
    ``UPDATE_FULL`` when no row is left (nothing is changed in either case).
    """
    if gyr.shape[0] != 3:
        return -1
    if acc.shape[0] != 3:
        return -2
    if mag.shape[0] == 3:
        mx, my, mz, c = mag[0], mag[1], mag[2], B_CF_MAG
    elif mag.shape[0] == 0:
        mx, my, mz, c = buf[B_NOMAG], buf[B_NOMAG + 1], buf[B_NOMAG + 2], B_CF_NOMAG
    else:
        return -3
    return update_core(buf, gyr[0], gyr[1], gyr[2], acc[0], acc[1], acc[2], mx, my, mz, c)


#: C signature of :func:`update_raw` (``rotorfusion._fastupdate`` calls it through a pointer).
UPDATE_RAW_SIGNATURE = numba.types.int64(numba.types.CPointer(numba.types.float64),
                                         numba.types.CPointer(numba.types.float64),
                                         numba.types.CPointer(numba.types.float64),
                                         numba.types.CPointer(numba.types.float64),
                                         numba.types.int64)


@kernel(inline=False)
def update_raw(bufp, gp, ap, mp, has_mag):  # type: ignore[no-untyped-def]
    """:func:`update_sample` on raw pointers, compiled as a C callback for the C fast path.

    ``bufp`` points to the buffer (``NBUF + 4 BLOCK`` entries), ``gp``, ``ap`` to 3 entries
    each, ``mp`` to 3 entries when ``has_mag`` (else unused: the zeros of ``B_NOMAG`` are read).
    The caller has checked the lengths; returns the row or ``UPDATE_FULL``.
    """
    buf = numba.carray(bufp, (NBUF + 4 * BLOCK,))
    g = numba.carray(gp, (3,))
    a = numba.carray(ap, (3,))
    if has_mag != 0:
        m = numba.carray(mp, (3,))
        return update_core(buf, g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2], B_CF_MAG)
    return update_core(buf, g[0], g[1], g[2], a[0], a[1], a[2], buf[B_NOMAG], buf[B_NOMAG + 1],
                       buf[B_NOMAG + 2], B_CF_NOMAG)
