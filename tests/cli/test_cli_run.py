"""`cornea run` and `cornea export` end to end (subprocesses; serial and mpirun -n 2)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from _cli import ROOT, cornea as _cornea

pytestmark = pytest.mark.serial  # these spawn their own (MPI) processes

SMALL = """
[mesh]
n_meridian = 8
n_layers = 3
symmetry = "{symmetry}"
[loading]
iop_max_mmHg = 15.0
steps = 3
"""




@pytest.fixture(scope="module")
def small_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    results = {}
    for name, symmetry, ranks in (("serial", "full", 1), ("mpi", "full", 2), ("quarter", "quarter", 1)):
        scene = base / f"{name}.toml"
        scene.write_text(SMALL.format(symmetry=symmetry))
        res = _cornea("run", str(scene), "-o", str(base / name), "--quiet", ranks=ranks)
        assert res.returncode == 0, res.stderr
        results[name] = base / name
    return results


def test_run_writes_every_output(small_runs):
    out = small_runs["serial"]
    for name in ("summary.json", "curve.csv", "iop_apex.png", "si_profile.png", "solution.npz",
                 "scene.toml", "fields/displacement.bp", "fields/trusses.pvd"):
        assert (out / name).exists(), name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["schema"] == "cornea-fenicsx/summary/1" and summary["status"] == "completed"
    assert {"dolfinx", "petsc", "cornea_fenicsx"} <= set(summary["versions"])
    steps = summary["steps"]
    assert [s["iop_mmHg"] for s in steps] == [5.0, 10.0, 15.0]
    apex = [s["apex_displacement_mm"] for s in steps]
    assert all(b > a > 0 for a, b in zip(apex, apex[1:]))
    assert all(s["iterations"] >= 1 and s["wall_s"] > 0 and s["residual_norms"] for s in steps)
    sol = np.load(out / "solution.npz")
    n_nodes = 9 * 9 * 4
    assert sol["displacement"].shape == (3, n_nodes, 3)
    np.testing.assert_array_equal(sol["iop_mmHg"], [5.0, 10.0, 15.0])


def test_solution_npz_is_in_export_node_order(small_runs, tmp_path):
    out = small_runs["serial"]
    res = _cornea("export", str(out / "scene.toml"), "-o", str(tmp_path / "model.npz"))
    assert res.returncode == 0, res.stderr
    model = np.load(tmp_path / "model.npz")
    ijs = model["node_grid_index"]
    apex = np.nonzero((ijs[:, 0] == 4) & (ijs[:, 1] == 4) & (ijs[:, 2] == 3))[0][0]
    disp = np.load(out / "solution.npz")["displacement"]
    summary = json.loads((out / "summary.json").read_text())
    assert disp[-1, apex, 2] == pytest.approx(summary["steps"][-1]["apex_displacement_mm"], rel=1e-12)
    # limbus nodes do not move (clamped)
    assert np.abs(disp[:, model["limbus_nodes"]]).max() == 0.0


def test_rerun_from_written_scene_reproduces(small_runs, tmp_path):
    out = small_runs["serial"]
    res = _cornea("run", str(out / "scene.toml"), "-o", str(tmp_path / "again"), "--quiet")
    assert res.returncode == 0, res.stderr
    a = json.loads((out / "summary.json").read_text())["steps"]
    b = json.loads((tmp_path / "again" / "summary.json").read_text())["steps"]
    assert [s["apex_displacement_mm"] for s in a] == [s["apex_displacement_mm"] for s in b]


def test_mpi_and_quarter_runs_equal_serial(small_runs):
    ref = json.loads((small_runs["serial"] / "summary.json").read_text())["steps"]
    for name in ("mpi", "quarter"):
        steps = json.loads((small_runs[name] / "summary.json").read_text())["steps"]
        np.testing.assert_allclose([s["apex_displacement_mm"] for s in steps],
                                   [s["apex_displacement_mm"] for s in ref], rtol=1e-8)
    mpi = json.loads((small_runs["mpi"] / "summary.json").read_text())
    assert mpi["mpi_ranks"] == 2
    np.testing.assert_allclose(np.load(small_runs["mpi"] / "solution.npz")["displacement"],
                               np.load(small_runs["serial"] / "solution.npz")["displacement"],
                               rtol=0, atol=1e-10)


def test_export_arrays(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(SMALL.format(symmetry="full").replace("n_meridian = 8", "n_meridian = 24"))
    res = _cornea("export", str(scene), "-o", str(tmp_path / "m.npz"))
    assert res.returncode == 0, res.stderr
    m = np.load(tmp_path / "m.npz")
    assert m["nodes"].shape == (2500, 3) and m["hexes"].shape == (1728, 8)
    assert m["trusses"].shape == (16320, 2) and np.count_nonzero(m["truss_kind"] == 0) == 2400
    assert m["posterior_faces"].shape == (576, 4)
    assert len(m["limbus_nodes"]) == 4 * 24 * 4 and len(m["posterior_limbus_nodes"]) == 4 * 24
    # VTK corner order: the signed volume of each hexahedron's corner tetrahedron is positive
    x = m["nodes"][m["hexes"]]
    vol = np.einsum("ij,ij->i", np.cross(x[:, 1] - x[:, 0], x[:, 3] - x[:, 0]), x[:, 4] - x[:, 0])
    assert np.all(vol > 0)
    assert _cornea("export", str(scene), "-o", str(tmp_path / "m.txt")).returncode == 2


def _read_vtu(path):
    """{name: array} of a binary (base64, UInt64 header) VTU file, plus the piece's sizes."""
    import base64
    import xml.etree.ElementTree as ET

    types = {"Float64": "<f8", "Int64": "<i8", "Int32": "<i4", "UInt8": "u1"}
    root = ET.parse(path).getroot()
    assert root.get("header_type") == "UInt64"
    piece = root.find(".//Piece")
    arrays = {}
    for da in root.iter("DataArray"):
        raw = base64.b64decode(da.text)
        n = int(np.frombuffer(raw[:8], "<u8")[0])
        assert n == len(raw) - 8
        a = np.frombuffer(raw[8:], types[da.get("type")])
        arrays[da.get("Name") or "points"] = a.reshape(-1, int(da.get("NumberOfComponents")))
    return arrays, int(piece.get("NumberOfPoints")), int(piece.get("NumberOfCells"))


def test_vtu_fields_decode_to_the_solution(small_runs):
    """The ParaView files hold the solved displacement (binary arrays decode exactly)."""
    out = small_runs["serial"]
    sol = np.load(out / "solution.npz")["displacement"][-1]
    trusses, n_pts, n_cells = _read_vtu(sorted((out / "fields").glob("trusses_*.vtu"))[-1])
    np.testing.assert_array_equal(trusses["displacement"], sol)
    assert trusses["points"].shape == (n_pts, 3) and trusses["connectivity"].shape == (2 * n_cells, 1)
    assert np.all(trusses["stretch"] > 0.9) and set(np.unique(trusses["kind"])) <= {0, 1}
    surface, n_pts, n_cells = _read_vtu(out / "fields" / "anterior_surface.vtu")
    assert surface["connectivity"].max() == n_pts - 1 and len(surface["types"]) == n_cells
    assert np.all(np.isfinite(surface["thickness_mm"])) and np.all(surface["thickness_mm"] > 0.4)


def test_quarter_fields_show_the_whole_cornea(small_runs):
    """A quarter model's ParaView files hold the whole cornea, equal to the full model's:
    the trusses (forces of symmetry-plane trusses restored to their whole area) and the
    anterior surface."""
    full, quarter = small_runs["serial"], small_runs["quarter"]
    for pattern in ("trusses_*.vtu", "anterior_surface.vtu"):
        a, n_a, c_a = _read_vtu(sorted((quarter / "fields").glob(pattern))[-1])
        b, n_b, c_b = _read_vtu(sorted((full / "fields").glob(pattern))[-1])
        assert (n_a, c_a) == (n_b, c_b) and a.keys() == b.keys()
        for name in a:
            np.testing.assert_allclose(a[name], b[name], rtol=1e-7, atol=1e-10, err_msg=f"{pattern}: {name}")
    assert (quarter / "fields" / "displacement.bp").is_dir()
    assert json.loads((quarter / "summary.json").read_text())["mirrored"] is True


def test_the_command_line_ends_the_process_after_petsc_and_mpi_finalise(tmp_path):
    """`cornea` ends its process itself (cli.end_process, skipping Python's tear-down), but only
    after PETSc's and MPI's finalisation: PETSc's -log_view still prints its summary, on 2 ranks
    mpirun sees both end cleanly, and the status is the command's."""
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL.format(symmetry="quarter"))
    for ranks in (1, 2):
        res = _cornea("run", str(scene), "-o", str(tmp_path / f"r{ranks}"), "--quiet", ranks=ranks,
                      env={"PETSC_OPTIONS": "-log_view"})
        assert res.returncode == 0, res.stderr
        assert res.stdout.count("PETSc Performance Summary") == 1, res.stdout[-2000:]
        assert f"with {ranks} process" in res.stdout
    bad = _cornea("run", str(scene), "-o", str(tmp_path / "bad"), "--set", "loading.steps=0")
    assert bad.returncode == 2 and not (tmp_path / "bad").exists()


def test_a_profiled_command_line_exits_normally_and_the_profile_is_written(tmp_path):
    """Under a profiler `cornea` leaves through Python's own exit, where the profiler writes."""
    profile = tmp_path / "cornea.prof"
    res = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(profile), "-m", "cornea_fenicsx.cli",
                          "check", str(ROOT / "demos" / "healthy-inflation.toml")],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "valid" in res.stdout and profile.stat().st_size > 0


@pytest.mark.parametrize("scene, sets", [
    ("healthy-inflation.toml", ["loading.iop_mmHg=[5.0, 15.0]"]),
    ("keratoconus.toml", ["loading.iop_mmHg=[5.0, 15.0]", "damage.progression_steps=1"]),
])
def test_the_plot_workers_compute_the_clinical_states_and_maps_of_a_run_in_line(tmp_path, scene, sets):
    """The reference and final clinical states are computed by the plot worker (its partner
    drawing beside it) and handed back: the summary's numbers and every figure are those of a
    run that draws and computes all in line. The worker's run is the `cornea` console script,
    which starts its worker before the MPI bootstrap (plot_process.prestart)."""
    runs = {}
    for workers in ("0", "2"):
        out = tmp_path / f"w{workers}"
        args = ["run", str(ROOT / "demos" / scene), "-o", str(out), "--quiet"] + [a for s in sets for a in ("--set", s)]
        env = {**os.environ, "CORNEA_PLOT_WORKERS": workers}
        if workers == "0":
            res = _cornea(*args, env=env)
        else:
            res = subprocess.run([str(Path(sys.executable).parent / "cornea"), *args], capture_output=True,
                                 text=True, cwd=ROOT, timeout=600, env=env)
        assert res.returncode == 0, res.stderr
        runs[workers] = out
    inline, worker = (json.loads((runs[w] / "summary.json").read_text()) for w in ("0", "2"))
    assert "error" not in inline["clinical"] and inline["clinical"] == worker["clinical"]
    assert [s.get("clinical") for s in inline["steps"]] == [s.get("clinical") for s in worker["steps"]]
    figures = sorted(p.name for p in runs["0"].glob("*.png"))
    assert {"power_axial_reference.png", "pachymetry_final.png", "power_tangential_final.png"} <= set(figures)
    for name in figures:
        assert (runs["2"] / name).read_bytes() == (runs["0"] / name).read_bytes(), name
