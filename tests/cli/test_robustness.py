"""Failure handling, restart, interruption, atomic reruns and hardened input (subprocesses)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _cli import ROOT, cornea as _cornea

pytestmark = pytest.mark.serial  # these spawn their own (MPI) processes

SMALL = """
[mesh]
n_meridian = 8
n_layers = 3
symmetry = "quarter"
[loading]
iop_max_mmHg = 30.0
steps = 6
[output]
fields = false
"""




def _summary(d):
    return json.loads((Path(d) / "summary.json").read_text())


@pytest.fixture
def scene(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


@pytest.mark.parametrize("ranks", [1, 2])
def test_interrupted_then_restarted_run_equals_uninterrupted(scene, tmp_path, ranks):
    full, part = tmp_path / "full", tmp_path / "part"
    assert _cornea("run", str(scene), "-o", str(full), "--quiet", ranks=ranks).returncode == 0
    res = _cornea("run", str(scene), "-o", str(part), "--quiet", ranks=ranks,
                  env={"CORNEA_TEST_INTERRUPT_AFTER_LEVEL": "3"})
    assert res.returncode == 130, res.stderr
    assert _summary(part)["status"] == "interrupted" and len(_summary(part)["steps"]) == 3
    res = _cornea("run", str(scene), "--restart", str(part), "--quiet", ranks=ranks)
    assert res.returncode == 0, res.stderr
    a = np.load(full / "solution.npz")["displacement"]
    b = np.load(part / "solution.npz")["displacement"]
    assert a.shape == b.shape == (6, 9 * 9 * 4, 3)  # the quarter solved, the whole cornea shown
    np.testing.assert_allclose(b[-1], a[-1], rtol=0, atol=1e-10 * np.abs(a[-1]).max())
    assert _summary(part)["status"] == "completed"


def test_sigint_saves_state_and_exits_cleanly(scene, tmp_path):
    scene.write_text(SMALL.replace("steps = 6", "steps = 200"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cornea_fenicsx.cli", "run", str(scene), "-o", str(out), "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "restart.npz").exists() and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    s = _summary(out)
    assert s["status"] == "interrupted" and 1 <= len(s["steps"]) < 200
    assert np.load(out / "solution.npz")["displacement"].shape[0] == len(s["steps"])


def test_ctrl_c_in_a_terminal_stops_the_run_not_its_figures(scene, tmp_path):
    """A terminal sends Ctrl-C's SIGINT to the whole foreground process group: the run stops
    after its last converged level (exit 130) and still writes every figure of it, drawn by the
    plot worker, which is in a session of its own."""
    scene.write_text(SMALL.replace("steps = 6", "steps = 200"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cornea_fenicsx.cli", "run", str(scene), "-o", str(out), "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.time() + 120
    while not (out / "restart.npz").exists() and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert _summary(out)["status"] == "interrupted"
    for name in ("iop_apex.png", "si_profile.png", "power_tangential_final.png", "pachymetry_reference.png"):
        assert (out / name).stat().st_size > 0, name


def test_impossible_step_exits_3_and_keeps_converged_outputs(scene, tmp_path):
    out = tmp_path / "out"
    # without collagen the crosslinks' force peak (lambda = 1.109) caps the IOP the cornea
    # bears near 31 mmHg: 200 mmHg is impossible, 5 and 10 are not
    res = _cornea("run", str(scene), "-o", str(out), "--quiet",
                  "--set", "loading.iop_mmHg=[5.0, 10.0, 200.0]", "--set", "materials.collagen.k1_MPa=0.0",
                  "--set", "solver.max_cutbacks=4")
    assert res.returncode == 3
    assert len(res.stderr.strip().splitlines()) == 1 and "200" in res.stderr
    s = _summary(out)
    assert s["status"] == "failed" and [st["iop_mmHg"] for st in s["steps"]] == [5.0, 10.0]
    assert np.load(out / "solution.npz")["displacement"].shape[0] == 2
    assert (out / "iop_apex.png").exists() and (out / "restart.npz").exists()


def test_rerun_into_the_same_directory_leaves_no_old_results(scene, tmp_path):
    out = tmp_path / "out"
    assert _cornea("run", str(scene), "-o", str(out), "--quiet", "--set", "output.fields=true").returncode == 0
    assert (out / "fields").exists() and (out / "iop_apex.png").exists()
    assert _cornea("run", str(scene), "-o", str(out), "--quiet", "--set", "output.plots=false",
                   "--set", "loading.steps=2").returncode == 0
    assert not (out / "fields").exists() and not (out / "iop_apex.png").exists()
    assert len(_summary(out)["steps"]) == 2 and len((out / "curve.csv").read_text().splitlines()) == 4


def test_restart_refuses_a_different_scene(scene, tmp_path):
    out = tmp_path / "out"
    _cornea("run", str(scene), "-o", str(out), "--quiet", env={"CORNEA_TEST_INTERRUPT_AFTER_LEVEL": "1"})
    res = _cornea("run", str(scene), "--restart", str(out), "--set", "materials.collagen.k1_MPa=2.0")
    assert res.returncode == 2 and "--restart" in res.stderr


@pytest.mark.parametrize("csv_text, field", [
    ("", "--data"), ("iop,apex\n1,2\n", "--data"), ("iop_mmHg,apex_mm\n", "--data"),
    ("iop_mmHg,apex_mm\n5,abc\n", "line 2"), ("iop_mmHg,apex_mm\n5,nan\n", "line 2"),
    ("iop_mmHg,apex_mm\n10,0.1\n5,0.05\n", "iop_mmHg"), ("iop_mmHg,apex_mm,sd_mm\n5,0.1,0\n", "sd_mm"),
    ("iop_mmHg,apex_mm\n5,0.1,7\n", "line 2"),
])
def test_calibration_csv_errors(scene, tmp_path, csv_text, field):
    data = tmp_path / "curve.csv"
    data.write_text(csv_text)
    out = tmp_path / "cal"
    res = _cornea("calibrate", str(scene), "--data", str(data), "--fit", "k1", "-o", str(out))
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and field in res.stderr
    assert not out.exists()


def test_unknown_fit_parameter(scene, tmp_path):
    data = tmp_path / "curve.csv"
    data.write_text("iop_mmHg,apex_mm\n5,0.05\n")
    res = _cornea("calibrate", str(scene), "--data", str(data), "--fit", "k9")
    assert res.returncode == 2 and "--fit" in res.stderr
