"""`cornea mesh`: the JSON report and one-line errors with exit status 2."""

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.serial  # spawns its own processes


def _run(*args):
    return subprocess.run([sys.executable, "-m", "cornea_fenicsx.cli", "mesh", *args],
                          capture_output=True, text=True)


def test_json_report_fig2a(tmp_path):
    out = tmp_path / "m.msh"
    res = _run("--n-meridian", "24", "--n-layers", "3", "--json", "-o", str(out))
    assert res.returncode == 0, res.stderr
    rep = json.loads(res.stdout)
    assert (rep["nodes"], rep["cells"]) == (2500, 1728)
    assert rep["trusses"] == {"total": 16320, "collagen": 2400, "crosslink": 13920}
    assert rep["mean_shape_factor"] > 1 and rep["min_scaled_jacobian"] > 0
    assert abs(rep["apex_elevation_mm"] - 2.48) < 0.1 and abs(rep["central_thickness_mm"] - 0.57) < 0.006
    assert out.exists() and out.stat().st_size > 0


@pytest.mark.parametrize("args, field", [
    (["--n-meridian", "24", "--n-layers", "4"], "--n-layers"),
    (["--n-meridian", "1", "--n-layers", "3"], "--n-meridian"),
    (["--n-meridian", "25", "--n-layers", "3", "--symmetry", "quarter"], "--symmetry"),
    (["--n-meridian", "24", "--n-layers", "3", "--thickness", "0"], "--thickness"),
    (["--n-meridian", "24", "--n-layers", "3", "--symmetry", "eighth"], "--symmetry"),
])
def test_invalid_arguments_exit_2_with_one_line(args, field, tmp_path):
    out = tmp_path / "never.msh"
    res = _run(*args, "-o", str(out))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0]
    assert not out.exists()
