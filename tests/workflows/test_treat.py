"""`cornea treat` (workflows/treat.py): zero treatments reproduce the untreated eye, CXL stiffens
a keratoconus monotonically, PRK's achieved against intended power, serial = mpirun -n 2, the
reduced model = the full one, and bad input is refused with exit status 2 and one line."""

import json
from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.cli import main
from cornea_fenicsx.workflows.scene import Scene
from cornea_fenicsx.workflows.schema import build
from cornea_fenicsx.workflows.treat import FIGURES, TreatSettings, treat

SMALL = {"mesh": {"n_meridian": 8, "n_layers": 3, "symmetry": "quarter"}, "loading": {"iop_mmHg": [7.5, 15.0]},
         "output": {"fields": False, "plots": False}}
KERATOCONUS = {"d_max": 1.0, "radius_mm": 2.5, "centre_x_mm": 0.0, "centre_y_mm": -1.0}


@pytest.fixture
def shared_dir(tmp_path, comm):
    """A directory every rank sees (rank 0's tmp_path)."""
    return Path(comm.bcast(str(tmp_path), root=0))


def table(**sections):
    t = json.loads(json.dumps(SMALL))
    for name, values in sections.items():
        t.setdefault(name, {}).update(values)
    return t


def run(t, outdir, comm, unload=False):
    summary = treat(build(Scene, t), outdir, comm, TreatSettings(unload=unload))
    return comm.bcast(summary, root=0)


def test_zero_crosslinking_reproduces_the_untreated_eye(comm, shared_dir):
    """Unload, factor 1, reload: the treated eye is the untreated one to 1e-12."""
    ones = {"k1_factor": 1.0, "epsilon_factor": 1.0, "mu1_factor": 1.0, "mu2_factor": 1.0}
    s = run(table(crosslinking={"enabled": True, **ones}), shared_dir / "cxl", comm, unload=True)
    assert s["stress_free"]["performed"] and s["stress_free"]["final_max_surface_mismatch_mm"] <= 1e-3
    apex = s["treatment"]["apex_displacement_mm"]
    assert abs(apex["delta"]) <= 1e-12 * apex["pre"]
    assert abs(s["treatment"]["sim_k"]["mean_D"]["delta"]) < 1e-9


def test_zero_correction_reproduces_the_untreated_eye(comm, shared_dir):
    s = run(table(surgery={"kind": "prk", "correction_D": 0.0}), shared_dir / "prk0", comm)
    apex = s["treatment"]["apex_displacement_mm"]
    assert abs(apex["delta"]) <= 1e-12 * apex["pre"]
    assert abs(s["treatment"]["prk"]["achieved_keratometric_D"]) < 1e-7  # (the fit amplifies round-off)


def test_crosslinking_flattens_the_cone_monotonically(comm, shared_dir):
    """A keratoconus (Table 1 its stress-free reference, as in the paper) of d_max = 0.5:
    apex displacement, Kmax and the power at the cone fall as the factor grows. (With the
    paper's d_max = 1 the cone's centre has no stiffness for a factor to multiply: Kmax rises,
    docs/treatments.md.)"""
    apex, kmax, cone = [], [], []
    for f in (1.5, 3.0):
        cxl = {"enabled": True, "k1_factor": f, "epsilon_factor": f, "mu1_factor": f, "mu2_factor": f}
        s = run(table(mesh={"n_meridian": 12, "symmetry": "auto"}, damage={**KERATOCONUS, "d_max": 0.5},
                      crosslinking=cxl),
                shared_dir / f"kc{f}", comm)
        assert s["post"]["clinical"] and "cone" in s["treatment"]
        if not apex:
            apex.append(s["treatment"]["apex_displacement_mm"]["pre"])
            kmax.append(s["treatment"]["kmax"]["pre"]["power_D"])
            cone.append(s["treatment"]["cone"]["pre_power_D"])
        apex.append(s["treatment"]["apex_displacement_mm"]["post"])
        kmax.append(s["treatment"]["kmax"]["post"]["power_D"])
        cone.append(s["treatment"]["cone"]["post_power_D"])
    assert np.all(np.diff(apex) < 0) and np.all(np.diff(kmax) < 0) and np.all(np.diff(cone) < 0)


def test_prk_achieved_against_intended(comm, shared_dir):
    t = table(mesh={"n_meridian": 12}, surgery={"kind": "prk", "correction_D": -4.0},
              output={"plots": True})
    s = run(t, shared_dir / "prk", comm, unload=True)
    prk, surgery = s["treatment"]["prk"], s["treatment"]["surgery"]
    assert abs(prk["rigid_keratometric_D"] - prk["intended_keratometric_D"]) < 0.1
    assert 0.7 < prk["achieved_keratometric_D"] / prk["intended_keratometric_D"] < 1.1
    assert prk["difference_keratometric_D"] == pytest.approx(prk["achieved_keratometric_D"]
                                                             - prk["intended_keratometric_D"])
    assert s["treatment"]["thinnest"]["delta_um"] == pytest.approx(-surgery["centre_depth_um"], abs=10.0)
    for name in FIGURES.values():
        assert (shared_dir / "prk" / name).stat().st_size > 1000
    assert (shared_dir / "prk" / "ablated_nodes.npz").exists()
    on_disk = json.loads((shared_dir / "prk" / "summary.json").read_text())
    assert on_disk["treatment"]["prk"] == prk


def test_serial_equals_parallel(comm, shared_dir, tmp_path):
    if comm.size == 1:
        pytest.skip("compares COMM_WORLD with COMM_SELF: run under mpirun -n 2")
    t = table(damage=KERATOCONUS, mesh={"symmetry": "half"}, crosslinking={"enabled": True})
    parallel = run(t, shared_dir / "world", comm)
    serial = run(t, tmp_path / f"self{comm.rank}", MPI.COMM_SELF)
    for key in ("pre", "post"):
        assert parallel[key]["apex_displacement_mm"] == pytest.approx(serial[key]["apex_displacement_mm"], rel=1e-9)
    assert parallel["treatment"]["kmax"]["post"]["power_D"] == pytest.approx(
        serial["treatment"]["kmax"]["post"]["power_D"], abs=1e-7)


def test_reduced_model_equals_the_full_one(comm, shared_dir):
    """A centred treatment keeps the quarter model valid (CXL with an exponential profile and a
    smooth edge, plus PRK)."""
    cxl = {"enabled": True, "profile": "exponential", "edge_width_mm": 1.0}
    surgery = {"kind": "prk", "correction_D": -3.0}
    out = {}
    for sym in ("quarter", "full"):
        out[sym] = run(table(mesh={"symmetry": sym}, crosslinking=cxl, surgery=surgery), shared_dir / sym, comm)
    q, f = out["quarter"]["treatment"], out["full"]["treatment"]
    assert q["apex_displacement_mm"]["post"] == pytest.approx(f["apex_displacement_mm"]["post"], rel=1e-8)
    assert q["prk"]["achieved_keratometric_D"] == pytest.approx(f["prk"]["achieved_keratometric_D"], abs=1e-6)


@pytest.mark.serial
@pytest.mark.parametrize("overrides, key", [
    (["crosslinking.enabled=true", "crosslinking.depth_um=-100"], "crosslinking.depth_um"),
    (["crosslinking.enabled=true", "crosslinking.zone_diameter_mm=12"], "crosslinking.zone_diameter_mm"),
    (["crosslinking.enabled=true", "crosslinking.k1_factor=0"], "crosslinking.k1_factor"),
    (["crosslinking.enabled=true", "crosslinking.centre_x_mm=1", "mesh.symmetry='half'"], "mesh.symmetry"),
    (["surgery.kind='prk'", "surgery.correction_D=-20"], "surgery.correction_D"),
    (["surgery.kind='prk'", "surgery.optical_zone_mm=9.5"], "surgery.optical_zone_mm"),
    (["surgery.kind='prk'", "surgery.cylinder_D=-1"], "surgery.cylinder_D"),
    (["surgery.kind='lasik'"], "surgery.kind"),
    ([], "crosslinking.enabled"),
])
def test_bad_input_is_refused_with_one_line(overrides, key, tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text("[mesh]\nn_meridian = 8\n")
    args = ["treat", str(path), "-o", str(tmp_path / "out")]
    for text in overrides:
        args += ["--set", text]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"cornea: error: {key}:"), err
    assert not (tmp_path / "out").exists()


@pytest.mark.serial
def test_cornea_run_refuses_surgery_and_auto_symmetry_follows_the_zone(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text("[mesh]\nn_meridian = 8\n[surgery]\nkind = 'prk'\ncorrection_D = -2.0\n")
    assert main(["run", str(path), "-o", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.startswith("cornea: error: surgery.kind:")
    off = build(Scene, {"mesh": {"n_meridian": 8}, "crosslinking": {"enabled": True, "centre_y_mm": -0.5}})
    assert off.resolved_mesh.symmetry == "half"
    off = build(Scene, {"mesh": {"n_meridian": 8}, "crosslinking": {"enabled": True, "centre_x_mm": 0.5}})
    assert off.resolved_mesh.symmetry == "full"
