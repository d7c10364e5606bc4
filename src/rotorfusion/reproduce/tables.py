"""The paper's Tables 1 and 2, measured: which kernels are counted, on which sample.

Each row runs a kernel of the library (the DCM rotor, the gyro rotor, the filter step, the
output conversion) on :class:`~rotorfusion.reproduce.opcount.Counting` numbers, for one
documented sample, in the configuration :meth:`rotorfusion.FilterParams.paper`. The paper's
numbers are kept here, as printed, only to be shown beside the measured ones.
"""

from __future__ import annotations

import inspect
import re
import sys
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np

from .opcount import Counting, OpCounter, SourceLine, blend_lines, counting_kernel, source_sections, value_of

__all__ = [
    "PAPER_TABLE1",
    "PAPER_TABLE2",
    "SAMPLE",
    "STEP_PARTS",
    "OpCount",
    "StepCount",
    "count_dcm",
    "count_dcm_rotor",
    "count_gyro_rotor",
    "count_step",
    "operation_tables",
    "step_breakdown",
]

# Tables 1 and 2: which kernels are counted, on which sample, beside the paper's numbers

#: The paper's Table 1 (cost of q_rs) and Table 2 (gyro integration and complementary filter),
#: as printed: + , ×, /, √ (and cos in Table 1).
PAPER_TABLE1 = {
    "dcm_exact": {"add": 13, "mul": 5, "div": 1, "sqrt": 1, "cos": 0},
    "dcm_fast": {"add": 15, "mul": 9, "div": 0, "sqrt": 0, "cos": 0},
}
PAPER_TABLE2 = {
    "integration": {"add": 3, "mul": 7, "div": 0, "sqrt": 0},
    "complementary": {"add": 24, "mul": 16, "div": 0, "sqrt": 0},
}
#: The paper's text on Table 1's first row: "1 conditional branch".
PAPER_DCM_BRANCHES = 1


@dataclass(frozen=True)
class OpCount:
    """Counts of one measured row: totals, per function, per line of the root kernel."""

    name: str
    total: dict[str, int]
    by_function: dict[str, dict[str, int]]
    by_root_line: dict[int, dict[str, int]]

    @classmethod
    def from_counter(cls, name: str, counter: OpCounter) -> OpCount:
        """A frozen copy of the tallies of ``counter``, named ``name``."""
        return cls(name, dict(counter.total),
                   {k: dict(v) for k, v in counter.by_function.items()},
                   {k: dict(v) for k, v in counter.by_root_line.items()})

    def get(self, category: str) -> int:
        """The count of ``category`` (0 when absent)."""
        return int(self.total.get(category, 0))


def _sum(counts: Iterable[dict[str, int]]) -> dict[str, int]:
    out: Counter = Counter()
    for c in counts:
        out.update(c)
    return dict(out)


def _call_by_name(fn: Any, values: dict[str, Any]) -> Any:
    names = list(inspect.signature(fn).parameters)
    missing = [n for n in names if n not in values]
    if missing:
        raise ValueError(f"{fn.__name__} takes parameter(s) {missing} that the operation count "
                         f"does not supply; update rotorfusion.reproduce.opcount")
    return fn(*[values[n] for n in names])


def count_dcm_rotor(q_nwu: Any, isqrt: int) -> OpCount:
    """Count eqs. (6)–(10) (:func:`~rotorfusion.vectors.dcm.dcm_rotor`) for one orientation.

    Parameters
    ----------
    q_nwu : array_like (4,)
        Sensor-to-NWU orientation. The columns ``[m' c a]`` of eq. (5) are the rows of its
        rotation matrix, i.e. the sensor data after the orthogonalisation and normalisation of
        eq. (5): the scope of the paper's Table 1. It decides which branch of eq. (9) is taken.
    isqrt : int
        ``rotorfusion._scalar.ISQRT_*``: exact or fast inverse square root.

    Returns
    -------
    OpCount
    """
    from ..quaternion import matrix_from_quaternion

    dcm_module = sys.modules["rotorfusion.vectors.dcm"]
    R = matrix_from_quaternion(q_nwu)
    counter = OpCounter()
    fn = counting_kernel(dcm_module.dcm_rotor, counter)
    cols = [Counting(float(v), counter) for v in R.reshape(-1)]  # rows: north, west, up in sensor axes
    fn(*cols, isqrt)
    return OpCount.from_counter("dcm_rotor", counter)


def count_dcm(acc: Any, mag: Any, isqrt: int) -> OpCount:
    """Count the whole q_rs of the filter, TRIAD (eq. 5) and checks included (``dcm_nwu``).

    Parameters
    ----------
    acc, mag : array_like (3,)
        Specific force (m/s²) and field (µT) in the sensor frame.
    isqrt : int
        ``rotorfusion._scalar.ISQRT_*``.

    Returns
    -------
    OpCount
    """
    dcm_module = sys.modules["rotorfusion.vectors.dcm"]
    counter = OpCounter()
    fn = counting_kernel(dcm_module.dcm_nwu, counter)
    fn(*[Counting(v, counter) for v in (*acc, *mag)], isqrt)
    return OpCount.from_counter("dcm_nwu", counter)


def count_gyro_rotor(h: Any, order: int) -> OpCount:
    """Count the gyro rotor of eqs. (11)–(12) (``gyro_rotor``).

    Parameters
    ----------
    h : array_like (3,)
        Half the rotation vector, ``ω dt / 2`` (rad).
    order : int
        The kernel's rotor code (``rotorfusion.filters.params.GYRO_ROTORS``).

    Returns
    -------
    OpCount
    """
    from ..filters import kernel as K

    counter = OpCounter()
    counting_kernel(K.gyro_rotor, counter)(*[Counting(v, counter) for v in h], order)
    return OpCount.from_counter("gyro_rotor", counter)


@dataclass(frozen=True)
class StepCount:
    """The counts of one filter step and of its output conversion, and their consistency check.

    ``max_state_difference`` compares the state after the counting run with the state after the
    compiled step on the same inputs (0 up to rounding: the counted path is the real path).
    """

    step: OpCount
    output: OpCount
    lines: list[SourceLine]
    blend_lines: set[int]
    flags: int
    max_state_difference: float


_SAMPLE_NAMES = ("gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz")


def count_step(params: Any, *, q: Any, gyr: Any, acc: Any, mag: Any, dt: float,
               frame: str = "ENU") -> StepCount:
    """Count one step of the library's filter kernel in the configuration ``params``.

    Parameters
    ----------
    params : FilterParams
        The configuration; its coefficient array decides every configuration branch.
    q : array_like (4,)
        The state before the step, sensor-to-earth in ``frame`` (initialised filter).
    gyr, acc, mag : array_like (3,)
        The sample: rad/s, m/s² (specific force), µT, sensor frame.
    dt : float
        Time step, s.
    frame : str
        Output frame (decides the output conversion's rotor).

    Returns
    -------
    StepCount

    Raises
    ------
    RuntimeError
        If the counting copy took another path than the compiled step (different flags).
    ValueError
        If the step takes a parameter this function does not know how to supply.
    """
    from ..conventions import Frame
    from ..filters import coefficients as CO
    from ..filters import kernel as K

    fr = Frame.parse(frame)
    cf = CO.coefficients(params, fr, True)
    st0 = CO.initial_state(np.asarray(q, dtype=float), fr)
    weights = CO.measurement_weight(params, np.array([float(dt)]))[0]
    values: dict[str, Any] = {"cf": cf.tolist(), "dt": float(dt), "k": float(weights[0]),
                              "kh": float(weights[-1])}
    counter = OpCounter()
    step = counting_kernel(K.step, counter)
    sample = dict(zip(_SAMPLE_NAMES, (float(v) for v in (*gyr, *acc, *mag)), strict=True))
    # count a steady-state step: the reference norms that the first step of a filter learns
    # (once, with a square root and a division) are taken from an uncounted compiled step
    warm = st0.copy()
    _call_by_name(K.step, {**values, **sample, "st": warm, "cf": cf})
    for i in (K.S_GNORM, K.S_MNORM, K.S_MDIP, K.S_AEX, K.S_AEY, K.S_AEZ, K.S_AVL):
        st0[i] = warm[i]
    st = st0.tolist()
    for i in (K.S_QW, K.S_QX, K.S_QY, K.S_QZ):
        st[i] = Counting(st[i], counter)
    values.update({name: Counting(v, counter) for name, v in sample.items()})
    values["st"] = st
    flags = int(_call_by_name(step, values))
    # the same step compiled, on the same inputs: the counted path must be the real one
    st_ref = st0.copy()
    flags_ref = int(_call_by_name(K.step, {**values, **sample, "st": st_ref, "cf": cf}))
    got = np.array([value_of(v) for v in st], dtype=float)
    diff = float(np.max(np.abs(got - st_ref)))
    if flags_ref != flags:
        raise RuntimeError(f"counting step took another path (flags {flags} != {flags_ref})")
    step_count = OpCount.from_counter("step", counter)
    out_counter = OpCounter()
    write = counting_kernel(K.write_output, out_counter)
    st_out = [Counting(value_of(v), out_counter) if i in (K.S_QW, K.S_QX, K.S_QY, K.S_QZ)
              else value_of(v) for i, v in enumerate(st)]
    write(st_out, cf.tolist(), flags, {}, 0)
    return StepCount(step=step_count, output=OpCount.from_counter("write_output", out_counter),
                     lines=source_sections(K.step),
                     blend_lines=blend_lines(K.step, ("qw", "qx", "qy", "qz"),
                                             ("sw", "sx", "sy", "sz")),
                     flags=flags, max_state_difference=diff)


def section_total(sc: StepCount, keyword: str) -> dict[str, int]:
    """Counts of the step lines under the numbered comment whose title contains ``keyword``.

    Returns an empty dict when no section title contains ``keyword`` (case-insensitive).
    """
    linenos = {ln.lineno for ln in sc.lines if keyword.lower() in ln.section.lower()}
    return _sum(c for n, c in sc.step.by_root_line.items() if n in linenos)


def lines_total(sc: StepCount, linenos: Iterable[int]) -> dict[str, int]:
    """Counts of the given step lines (with the kernels they call)."""
    wanted = set(linenos)
    return _sum(c for n, c in sc.step.by_root_line.items() if n in wanted)


#: The parts of one filter step, in order, as :func:`step_breakdown` names them.
STEP_PARTS = ("validity checks", "gyro integration", "prediction product", "measured rotor q_rs",
              "stateful sign", "blend, eq. (16)", "renormalisation", "other")


def step_breakdown(sc: StepCount, product_lines: set[int]) -> dict[str, dict[str, int]]:
    """The step's counts split into :data:`STEP_PARTS`, by the line each operation comes from.

    A line belongs to the gyro integration or the renormalisation by the numbered comment it
    falls under, to the product or the blend by :func:`count_step`'s line sets, to ``q_rs``
    or the stateful sign by the kernel it calls, and otherwise to the validity checks (lines
    before the first numbered comment, or testing finiteness and zero norms) or "other".
    """
    parts: dict[str, Counter] = {name: Counter() for name in STEP_PARTS}
    for ln in sc.lines:
        counts = sc.step.by_root_line.get(ln.lineno)
        if not counts:
            continue
        section = ln.section.lower()
        if "gyro rotor" in section:
            part = "gyro integration"
        elif ln.lineno in product_lines:
            part = "prediction product"
        elif "dcm_nwu(" in ln.text:
            part = "measured rotor q_rs"
        elif "stateful_scalar(" in ln.text:
            part = "stateful sign"
        elif ln.lineno in sc.blend_lines:
            part = "blend, eq. (16)"
        elif "renormalis" in section:
            part = "renormalisation"
        elif ln.section == "(start)" or "isfinite" in ln.text or "> ZERO" in ln.text or re.match(
                r"\s*if (not )?\w+_ok\b|\s*if \w+_ok and", ln.text):
            part = "validity checks"
        else:
            part = "other"
        parts[part].update(counts)
    return {k: dict(v) for k, v in parts.items() if v}


def _lines_json(lines: list[SourceLine], counts: dict[int, dict[str, int]]) -> list[dict[str, Any]]:
    return [{"lineno": ln.lineno, "section": ln.section, "text": ln.text.strip(),
             "counts": counts[ln.lineno]} for ln in lines if ln.lineno in counts]


class _Sample(TypedDict):
    euler_deg: tuple[float, float, float]
    gyr: tuple[float, float, float]
    dt: float


#: The sample every row is counted on (documented in the report): a generic orientation, a
#: moderate rotation rate and noise-free acc/mag, so that the measured rotor agrees in sign
#: with the prediction and D_0 is the largest diagonal of eq. (7).
SAMPLE: _Sample = {"euler_deg": (10.0, -20.0, 30.0), "gyr": (0.3, -0.2, 0.5), "dt": 0.01}


def operation_tables(params: Any = None) -> dict[str, Any]:
    """Measure every row of Tables 1 and 2 (and the whole step) on :data:`SAMPLE`.

    Parameters
    ----------
    params : FilterParams, optional
        The configuration of the step rows; ``FilterParams.paper()`` by default.

    Returns
    -------
    dict
        JSON-serialisable: ``table1``/``table2`` rows (``measured`` and ``paper`` counts),
        ``dcm_paths`` (the four branches of eq. (9)), per-line counts of ``dcm_rotor`` and of the
        step, and the consistency check of the counted step against the compiled one.
    """
    from .. import quaternion as quat
    from .. import simulate
    from .._scalar import ISQRT_EXACT, ISQRT_QUAKE
    from ..conventions import Frame, change_frame
    from ..filters import FilterParams
    from ..filters.params import GYRO_ROTORS

    params = FilterParams.paper() if params is None else params
    q = quat.quaternion_from_euler(SAMPLE["euler_deg"], degrees=True)  # ENU
    gyr = np.asarray(SAMPLE["gyr"])
    dt = SAMPLE["dt"]
    acc = quat.rotate(quat.conjugate(q), simulate.GRAVITY * Frame.ENU.up)
    mag = quat.rotate(quat.conjugate(q), simulate.earth_field(Frame.ENU))
    q_prev = quat.multiply(q, quat.conjugate(quat.quaternion_from_rotation_vector(gyr * dt)))
    q_nwu = change_frame(q, Frame.ENU, Frame.NWU)

    dcm_rows = {}
    paths: dict[str, dict[str, dict[str, int]]] = {"exact": {}, "fast": {}}
    path_q = [q_nwu] + [simulate.rotation_about(axis, np.radians(150.0))
                        for axis in np.eye(3)]  # D_1, D_2, D_3 largest
    for kind, isqrt in (("exact", ISQRT_EXACT), ("fast", ISQRT_QUAKE)):
        for k, qk in enumerate(path_q):
            paths[kind][str(k)] = count_dcm_rotor(qk, isqrt).total
        rotor = count_dcm_rotor(q_nwu, isqrt)
        dcm_rows[f"dcm_{kind}"] = rotor
        dcm_rows[f"dcm_full_{kind}"] = count_dcm(acc, mag, isqrt)
    rotor_lines = source_sections(sys.modules["rotorfusion.vectors.dcm"].dcm_rotor)

    sc = count_step(params, q=q_prev, gyr=gyr, acc=acc, mag=mag, dt=dt)
    default = count_step(FilterParams(), q=q_prev, gyr=gyr, acc=acc, mag=mag, dt=dt)
    product_lines = {ln.lineno for ln in sc.lines
                     if "prediction" in ln.section.lower() and "qmul" in ln.text}
    h = gyr * dt / 2.0
    table2 = {
        "gyro_rotor": count_gyro_rotor(h, GYRO_ROTORS[params.gyro_rotor]).total,
        "integration": section_total(sc, "gyro rotor"),
        "product": lines_total(sc, product_lines),
        "complementary": lines_total(sc, product_lines | sc.blend_lines),
        "step": sc.step.total,
        "output": sc.output.total,
        "sample_total": _sum([sc.step.total, sc.output.total]),
        "default_step": _sum([default.step.total, default.output.total]),
    }
    breakdown = step_breakdown(sc, product_lines)
    breakdown["output conversion"] = sc.output.total
    return {
        "breakdown": breakdown,
        "sample": dict(SAMPLE),
        "config": params.to_dict(),
        "table1": {k: v.total for k, v in dcm_rows.items()},
        "paper_table1": PAPER_TABLE1,
        "paper_table2": PAPER_TABLE2,
        "paper_dcm_branches": PAPER_DCM_BRANCHES,
        "dcm_paths": paths,
        "dcm_rotor_lines": _lines_json(rotor_lines, dcm_rows["dcm_exact"].by_root_line),
        "table2": table2,
        "step_lines": _lines_json(sc.lines, sc.step.by_root_line),
        "blend_lines": sorted(sc.blend_lines),
        "step_flags": sc.flags,
        "step_max_state_difference": sc.max_state_difference,
    }
