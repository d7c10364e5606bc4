"""The README's examples run as written."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BROAD = ROOT.parent / "shared" / "data" / "broad"
TRIAL = BROAD / "02_undisturbed_slow_rotation_B.hdf5"


def python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_has_both_setup_commands_first():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    first = text.index("make demo")
    assert first < text.index("make test") < text.index("```python")


@pytest.mark.skipif(not TRIAL.is_file(), reason=f"BROAD trial not found at {TRIAL}")
def test_readme_five_line_example_runs(capsys, monkeypatch):
    # as written, from the repository's folder (the trial is in ../shared/data/broad)
    monkeypatch.chdir(ROOT)
    code = python_blocks()[0]
    assert "../shared/data/broad/02_undisturbed_slow_rotation_B.hdf5" in code
    assert len([line for line in code.splitlines() if line.strip()]) <= 5
    env: dict = {}
    exec(compile(code, "README.md", "exec"), env)
    assert env["res"].quat.shape == (len(env["rec"]), 4)
    assert "total_deg" in capsys.readouterr().out


def test_readme_stream_example_runs():
    env = {"gyr": np.zeros(3), "acc": np.array([0.0, 0.0, 9.81]), "mag": np.array([0.0, 20, -40])}
    exec(compile("import rotorfusion as rf\n" + python_blocks()[1], "README.md", "exec"), env)
    assert env["q"].shape == (4,)
    assert env["saved"]["initialized"] is True
