"""The generated C on an emulated Cortex-M4F (QEMU mps2-an386): `make mcu` in short."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mcu():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("mcu_tool", ROOT / "tools" / "mcu.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mcu_tool"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_mcu_float_output_equals_the_host_build_to_the_bit():
    mcu = _mcu()
    why = mcu.tools_missing()
    if why:
        pytest.skip(f"the MCU comparison needs the ARM toolchain and QEMU: {why}")
    assert mcu.main(["--quick", "--samples", "120", "--no-write"]) == 0
