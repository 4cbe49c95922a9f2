"""`cornea run` with solver.method = "arc-length" (workflows/path.py): through the no-collagen
cornea's limit load to an answer (exit 0, status limit-load), the same equilibrium as Newton
on the stable branch, restart after an interrupt, serially and on two ranks."""

import json
from pathlib import Path

import numpy as np
import pytest

from _cli import cornea as _cornea

pytestmark = pytest.mark.serial  # these spawn their own (MPI) processes

# the no-collagen cornea (benchmarks/stability.py's variant): its crosslinks pass their force
# peak and the cornea has a limit load, 32.892 mmHg on this mesh (tests/solvers/test_arc_length_cornea.py)
NO_COLLAGEN = """
[mesh]
n_meridian = 6
n_layers = 3
symmetry = "quarter"
[materials.collagen]
k1_MPa = 0.0
[loading]
iop_mmHg = [40.0]
[solver]
method = "arc-length"
[solver.arc_length]
initial_arc_length = 0.1
max_steps = 12
limit_tolerance = 1e-6
[output]
fields = false
"""


def _summary(d):
    return json.loads((Path(d) / "summary.json").read_text())


@pytest.mark.parametrize("ranks", [1, 2])
def test_the_limit_load_is_the_answer_not_a_failure(tmp_path, ranks):
    scene = tmp_path / "no-collagen.toml"
    scene.write_text(NO_COLLAGEN)
    out = tmp_path / "out"
    res = _cornea("run", str(scene), "-o", str(out), "--quiet", ranks=ranks)
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if "limit load" in ln]
    assert len(lines) == 1 and "32.89" in lines[0] and "40 mmHg" in lines[0], res.stdout
    s = _summary(out)
    assert s["status"] == "limit-load" and s["failure"] is None
    limit = s["path"]["limit_load"]
    assert limit["kind"] == "maximum" and limit["refined"]
    assert limit["iop_mmHg"] == pytest.approx(32.892, abs=0.01)
    steps = s["steps"]
    assert len(steps) == 12 and s["path"]["end"] == "max_steps reached"
    k = limit["step"] - 1  # the first point past the limit
    assert all(t["stable"] and t["negative_pivots"] == 0 for t in steps[:k])
    assert all(not t["stable"] and t["negative_pivots"] >= 1 for t in steps[k:])
    assert steps[k]["limit_point"] and not any(t["limit_point"] for t in steps[:k])
    assert max(t["iop_mmHg"] for t in steps) < limit["iop_mmHg"] + 1e-6 < 40.0
    assert steps[-1]["iop_mmHg"] < steps[k]["iop_mmHg"]  # past the limit the IOP falls
    assert all(t["load_factor"] == pytest.approx(t["iop_mmHg"] / 40.0) for t in steps)
    assert (out / "iop_apex.png").stat().st_size > 0


def test_arc_length_meets_newton_on_the_stable_branch(tmp_path):
    """A healthy cornea to 15 mmHg: the path lands on the target, where Newton's load stepping
    gets the same equilibrium."""
    healthy = NO_COLLAGEN.replace("k1_MPa = 0.0", "k1_MPa = 0.3").replace("[40.0]", "[15.0]")
    scene = tmp_path / "healthy.toml"
    scene.write_text(healthy)
    arc, newton = tmp_path / "arc", tmp_path / "newton"
    assert _cornea("run", str(scene), "-o", str(arc), "--quiet").returncode == 0
    res = _cornea("run", str(scene), "-o", str(newton), "--quiet", "--set", 'solver.method="newton"')
    assert res.returncode == 0, res.stderr
    s = _summary(arc)
    assert s["status"] == "completed" and s["path"]["end"] == "target_load reached"
    assert s["steps"][-1]["iop_mmHg"] == pytest.approx(15.0, rel=1e-12)
    assert all(t["stable"] for t in s["steps"]) and s["path"]["limit_points"] == []
    a = np.load(arc / "solution.npz")["displacement"][-1]
    b = np.load(newton / "solution.npz")["displacement"][-1]
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-8 * np.abs(b).max())


@pytest.mark.parametrize("ranks", [1, 2])
def test_an_interrupted_path_goes_on_from_its_restart_file(tmp_path, ranks):
    scene = tmp_path / "no-collagen.toml"
    scene.write_text(NO_COLLAGEN)
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert _cornea("run", str(scene), "-o", str(whole), "--quiet", ranks=ranks).returncode == 0
    res = _cornea("run", str(scene), "-o", str(part), "--quiet", ranks=ranks,
                  env={"CORNEA_TEST_INTERRUPT_AFTER_LEVEL": "5"})
    assert res.returncode == 130, res.stderr
    assert _summary(part)["status"] == "interrupted" and len(_summary(part)["steps"]) == 5
    res = _cornea("run", str(scene), "--restart", str(part), "--quiet", ranks=ranks)
    assert res.returncode == 0, res.stderr
    a, b = _summary(whole), _summary(part)
    assert b["status"] == "limit-load" and len(b["steps"]) == len(a["steps"])
    for x, y in zip(a["steps"], b["steps"]):
        assert y["iop_mmHg"] == pytest.approx(x["iop_mmHg"], rel=1e-9)
        assert y["stable"] == x["stable"]
    assert b["path"]["limit_load"]["iop_mmHg"] == pytest.approx(a["path"]["limit_load"]["iop_mmHg"], rel=1e-9)
    u, v = (np.load(d / "solution.npz")["displacement"][-1] for d in (whole, part))
    np.testing.assert_allclose(v, u, rtol=0, atol=1e-9 * np.abs(u).max())


@pytest.mark.parametrize("text, key", [
    ('[solver]\nmethod = "arc-length"\n[solver.arc_length]\ninitial_arc_length = 0.0\n', "solver.arc_length.initial_arc_length"),
    ('[solver]\nmethod = "arc-length"\n[solver.arc_length]\ninitial_arc_length = -0.1\n', "solver.arc_length.initial_arc_length"),
    ('[solver.arc_length]\nmin_arc_length = 0.5\n', "solver.arc_length.initial_arc_length"),
    ('[solver.arc_length]\ntarget_load = 0.004\n', "solver.arc_length.target_load"),
    ('[solver.arc_length]\nmax_displacement = 0.0\n', "solver.arc_length.max_displacement"),
    ('[solver.arc_length]\nstability = "eigen"\n', "solver.arc_length.stability"),
    ('[damage]\nprogression_steps = 5\n', "damage.progression_steps"),
    ('[damage]\nd_max = 0.5\nprogression_steps = -1\n', "damage.progression_steps"),
    ('[damage]\nd_max = 0.5\nprogression_steps = 5\n[solver]\nmethod = "arc-length"\n', "damage.progression_steps"),
])
def test_bad_path_following_input_is_one_line_naming_the_key(tmp_path, text, key):
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    res = _cornea("run", str(scene), "-o", str(out))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0], res.stderr
    assert not out.exists()
