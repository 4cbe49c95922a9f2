"""A damage progression (damage.progression_steps, workflows/progression.py): pressurised, then
degraded in place. Its end is the equilibrium of the damaged cornea loaded directly (elastic:
the path does not matter), and where equilibrium is lost the critical severity is bracketed by
direct runs that do and do not converge."""

import json
from pathlib import Path

import numpy as np
import pytest

from _cli import cornea as _cornea

pytestmark = pytest.mark.serial  # these spawn their own processes

BASE = """
[mesh]
n_meridian = 8
n_layers = 3
symmetry = "half"
[damage]
d_max = {d_max}
progression_steps = {steps}
[loading]
iop_mmHg = {levels}
[output]
fields = false
plots = {plots}
"""
NO_COLLAGEN = "[materials.collagen]\nk1_MPa = 0.0\n"


def _run(tmp_path, name, extra="", **keys):
    text = BASE.format(**{"d_max": 1.0, "steps": 0, "levels": "[5.0, 10.0, 15.0]", "plots": "false", **keys})
    scene = tmp_path / f"{name}.toml"
    scene.write_text(text + extra)
    out = tmp_path / name
    res = _cornea("run", str(scene), "-o", str(out), "--quiet")
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return res, summary, out


def test_the_progression_ends_on_the_directly_damaged_equilibrium(tmp_path):
    res, grown, out = _run(tmp_path, "grown", steps=4, plots="true")
    assert res.returncode == 0, res.stderr
    res, direct, direct_out = _run(tmp_path, "direct")
    assert res.returncode == 0, res.stderr
    assert grown["status"] == "completed"
    assert grown["damage_progression"]["stable_up_to_d_max"] == 1.0
    assert grown["damage_progression"]["critical_d_max"] is None
    steps = grown["steps"]
    assert [s.get("d_max") for s in steps] == [None, None, None, 0.25, 0.5, 0.75, 1.0]
    assert all(s["iop_mmHg"] == 15.0 for s in steps[3:])
    apex = [s["apex_displacement_mm"] for s in steps[2:]]
    assert all(b > a for a, b in zip(apex, apex[1:]))  # the cone bulges as it weakens
    assert all("thinnest_um" in s["clinical"] for s in steps[3:])
    a = np.load(out / "solution.npz")["displacement"][-1]
    b = np.load(direct_out / "solution.npz")["displacement"][-1]
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-8 * np.abs(b).max())
    assert (out / "progression.png").stat().st_size > 0


def test_the_critical_severity_is_where_direct_loading_stops_converging(tmp_path):
    res, s, _ = _run(tmp_path, "critical", NO_COLLAGEN, steps=5, levels="[10.0, 20.0, 25.0]")
    assert res.returncode == 0, res.stderr
    assert s["status"] == "critical-damage" and "equilibrium lost" in res.stdout
    p = s["damage_progression"]
    critical = p["critical_d_max"]
    assert 0.4 < critical < p["not_reached_d_max"] <= 1.0
    assert p["stable_up_to_d_max"] == critical
    below, _, _ = _run(tmp_path, "below", NO_COLLAGEN, d_max=round(critical - 0.03, 4), levels="[10.0, 20.0, 25.0]")
    above, _, _ = _run(tmp_path, "above", NO_COLLAGEN, d_max=round(critical + 0.03, 4), levels="[10.0, 20.0, 25.0]")
    assert below.returncode == 0, below.stderr
    assert above.returncode == 3, above.stderr
