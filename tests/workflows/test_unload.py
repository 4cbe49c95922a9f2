"""Stress-free configuration (`cornea unload`), reference nodes from a file (mesh.reference_nodes)
and patient geometry from an elevation map ([topography]). Serial and mpirun -n 2."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cornea_fenicsx.geometry.elevation_map import TopographyParameters
from cornea_fenicsx.inputs import file_sha256
from cornea_fenicsx.results.files import write_reference_nodes
from cornea_fenicsx.cli import main
from cornea_fenicsx.errors import InputError
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid
from cornea_fenicsx.geometry.reference_nodes import reference_grid
from cornea_fenicsx.fem.mesh import cache_key
from cornea_fenicsx.workflows.scene import Scene
from cornea_fenicsx.workflows.schema import build
from cornea_fenicsx.workflows.scene_io import load_scene, scene_to_toml
from cornea_fenicsx.workflows.unload import unload

ROOT = Path(__file__).resolve().parents[2]
SMALL = {"mesh": {"n_meridian": 8, "n_layers": 3, "symmetry": "quarter"},
         "loading": {"iop_mmHg": [7.5, 15.0]},
         "output": {"fields": False, "plots": False, "clinical": False}}
TOL = 1e-3  # 1 um


@pytest.fixture
def shared_dir(tmp_path, comm):
    """A directory every rank sees (rank 0's tmp_path)."""
    return Path(comm.bcast(str(tmp_path), root=0))


def small_scene(**sections) -> Scene:
    table = json.loads(json.dumps(SMALL))
    for name, values in sections.items():
        table.setdefault(name, {}).update(values)
    return build(Scene, table)


def forward(scene, comm):
    """(reference nodes, displacement) at the scene's last level, grid order, every rank."""
    from cornea_fenicsx.workflows.factories import build_model, make_solver
    from cornea_fenicsx.solvers.stepping import ramp

    model = build_model(scene, comm)
    ramp(scene.loading.levels(), model.set_iop_mmHg, make_solver(scene, model))
    return model.cmesh.grid.nodes, comm.bcast(model.gather_displacement(), root=0)


def write_nodes(path, nodes, params, comm, **kw):
    if comm.rank == 0:
        write_reference_nodes(path, nodes, params, **kw)
    comm.barrier()
    return path


# ----------------------------------------------------------------------------- unload

def test_unload_then_reload_reproduces_the_measured_geometry(comm, shared_dir):
    scene = small_scene()
    result = unload(scene, comm)
    assert result.converged and 1 <= result.iterations <= 6
    assert result.mismatch_mm[0] > 0.05 and result.mismatch_mm[-1] <= TOL
    assert all(b < a for a, b in zip(result.mismatch_mm, result.mismatch_mm[1:]))
    X, x_meas = result.reference_nodes, result.measured_nodes
    # limbus fixed, symmetry-plane nodes stay in their planes, the cornea moves forward when loaded
    limbus = np.unique(build_grid(CorneaGeometry(), scene.mesh).facets["limbus"])
    assert np.abs(X[limbus] - x_meas[limbus]).max() == 0.0
    assert X[:, 2].max() < x_meas[:, 2].max() - 0.05
    # a fresh mesh (from the .msh cache) on the unloaded nodes, pressurised: the measured shape
    path = write_nodes(shared_dir / "unloaded.npz", X, scene.mesh, comm)
    reloaded = small_scene(mesh={"reference_nodes": str(path)})
    nodes, u = forward(reloaded, comm)
    np.testing.assert_array_equal(nodes, X)
    err = np.linalg.norm(nodes + u - x_meas, axis=1)
    surface = np.isin(build_grid(CorneaGeometry(), scene.mesh).node_ijs[:, 2], (0, 3))
    assert err[surface].max() <= TOL
    # the in-place moved mesh of the fixed point and the fresh mesh give the same solution
    assert err[surface].max() == pytest.approx(result.mismatch_mm[-1], abs=1e-9)


def test_zero_iop_is_the_identity(comm):
    result = unload(small_scene(), comm, iop_mmHg=0.0)
    assert result.converged and result.iterations == 0 and result.mismatch_mm == [0.0]
    np.testing.assert_array_equal(result.reference_nodes, result.measured_nodes)


def test_accelerations_agree(comm):
    scene = small_scene()
    plain = unload(scene, comm, acceleration="none", tolerance_mm=1e-5)
    fast = unload(scene, comm, acceleration="anderson", tolerance_mm=1e-5)
    assert plain.converged and fast.converged and fast.iterations < plain.iterations
    assert np.abs(plain.reference_nodes - fast.reference_nodes).max() < 2e-5


@pytest.mark.serial
def test_cli_unload_writes_a_runnable_scene(tmp_path):
    scene = tmp_path / "measured.toml"
    scene.write_text(scene_to_toml(small_scene()))
    out = tmp_path / "unloaded"
    assert main(["unload", str(scene), "-o", str(out), "--quiet"]) == 0
    for name in ("unload.json", "unloaded_nodes.npz", "unloaded.msh", "unloaded-scene.toml"):
        assert (out / name).exists(), name
    report = json.loads((out / "unload.json").read_text())
    assert report["schema"] == "cornea-fenicsx/unload/1" and report["converged"]
    assert report["iop_mmHg"] == 15.0 and report["final_max_surface_mismatch_mm"] <= TOL
    assert len(report["max_surface_mismatch_mm"]) == report["iterations"] + 1
    assert report["unloaded"]["central_thickness_mm"] > report["unloaded"]["measured_central_thickness_mm"]
    assert 'reference_nodes = "unloaded_nodes.npz"' in (out / "unloaded-scene.toml").read_text()
    # the scene is relocatable: run it from another directory, after moving DIR
    moved = tmp_path / "elsewhere"
    out.rename(moved)
    res = subprocess.run([sys.executable, "-m", "cornea_fenicsx.cli", "run", str(moved / "unloaded-scene.toml"),
                          "-o", str(tmp_path / "run"), "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr
    measured = np.load(moved / "unloaded_nodes.npz")["measured_nodes"]
    X = np.load(moved / "unloaded_nodes.npz")["nodes"]
    sol = np.load(tmp_path / "run" / "solution.npz")
    ijs, half = sol["node_grid_index"], small_scene().mesh.n_meridian // 2
    solved = {"full": True, "half": ijs[:, 0] >= half, "quarter": (ijs[:, 0] >= half) & (ijs[:, 1] >= half)}
    u = sol["displacement"][-1][solved[str(sol["solved_part"])]]  # the whole cornea's rows of the part
    assert np.linalg.norm(X + u - measured, axis=1).max() <= TOL


# ----------------------------------------------------------------------------- reference_nodes

def _grid_nodes(params=MeshParameters(8, 3, "quarter")):
    return build_grid(CorneaGeometry(), params).nodes.copy()


@pytest.mark.parametrize("case", ["missing", "shape", "nan", "not-npz", "no-array", "plane", "tangled", "meta", "auto"])
def test_invalid_reference_nodes_exit_2_naming_the_key(tmp_path, comm, capsys, case):
    path = tmp_path / "nodes.npz"
    nodes = _grid_nodes()
    params = MeshParameters(8, 3, "quarter")
    sets = []
    if case == "shape":
        write_reference_nodes(path, _grid_nodes(MeshParameters(6, 3, "quarter")), params)
    elif case == "nan":
        nodes[7, 1] = np.nan
        write_reference_nodes(path, nodes, params)
    elif case == "not-npz":
        path.write_text("x,y,z\n")
    elif case == "no-array":
        np.savez(path, coordinates=nodes)
    elif case == "plane":
        nodes[0, 0] = 1e-3  # node (4, 4, 0) lies on x = 0
        write_reference_nodes(path, nodes, params)
    elif case == "tangled":
        nodes[:, 2] *= -1.0
        write_reference_nodes(path, nodes, params)
    elif case == "meta":
        np.savez(path, nodes=nodes, n_layers=np.array(5))
    elif case == "auto":
        write_reference_nodes(path, nodes, params)
        sets = ["--set", "mesh.symmetry=auto"]
    scene = tmp_path / "s.toml"
    scene.write_text(scene_to_toml(small_scene()))
    capsys.readouterr()
    assert main(["check", str(scene), "--set", f"mesh.reference_nodes={path}", *sets]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cornea: error: mesh.reference_nodes:") and err.count("\n") == 1, err


def test_reference_nodes_relative_to_the_scene_and_keyed_by_content(tmp_path, comm):
    params = MeshParameters(8, 3, "quarter")
    nodes = _grid_nodes()
    nodes[:, 2] += 0.01 * (nodes[:, 0] ** 2 + nodes[:, 1] ** 2 < 4)  # a bump (limbus untouched)
    (tmp_path / "a").mkdir()
    write_reference_nodes(tmp_path / "a" / "n.npz", nodes, params)
    scene_file = tmp_path / "a" / "s.toml"
    scene_file.write_text('[mesh]\nn_meridian = 8\nn_layers = 3\nsymmetry = "quarter"\n'
                          'reference_nodes = "n.npz"\n')
    scene = load_scene(scene_file)
    assert scene.mesh.reference_nodes == str(tmp_path / "a" / "n.npz")
    np.testing.assert_array_equal(reference_grid(scene.geometry, scene.mesh).nodes, nodes)
    # the written scene (absolute path) reproduces it
    assert load_scene_text(tmp_path, scene_to_toml(scene)) == scene
    # same content elsewhere: same mesh; other content: another mesh; none: the biconic's key
    (tmp_path / "copy.npz").write_bytes((tmp_path / "a" / "n.npz").read_bytes())
    key = cache_key(scene.geometry, scene.mesh)
    other = MeshParameters(8, 3, "quarter", str(tmp_path / "copy.npz"))
    assert cache_key(scene.geometry, other) == key
    nodes[:, 2] += 1e-6 * (nodes[:, 0] ** 2 + nodes[:, 1] ** 2 < 4)
    write_reference_nodes(tmp_path / "copy.npz", nodes, params)
    assert cache_key(scene.geometry, MeshParameters(8, 3, "quarter", str(tmp_path / "copy.npz"))) != key
    assert cache_key(scene.geometry, params) != key


def load_scene_text(tmp_path, text):
    path = tmp_path / "written.toml"
    path.write_text(text)
    return load_scene(path)


# ----------------------------------------------------------------------------- topography

def elevation_csv(path, geometry=CorneaGeometry(), tilt=0.0):
    """Both surfaces of `geometry` sampled on a polar grid out to the limbus (mm, z anterior)."""
    r = np.linspace(0, geometry.limbus_radius_mm, 23)[1:]
    t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    R, T = np.meshgrid(r, t)
    x = np.concatenate([[0.0], (R * np.cos(T)).ravel()])
    y = np.concatenate([[0.0], (R * np.sin(T)).ravel()])
    ant, post = geometry.anterior_z(x, y) + tilt * x, geometry.posterior_z(x, y)
    rows = ["x,y,anterior_z,posterior_z"] + [f"{a:.17g},{b:.17g},{c:.17g},{d:.17g}"
                                             for a, b, c, d in zip(x, y, ant, post)]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_elevation_map_of_a_biconic_gives_the_biconic_answer(comm, shared_dir):
    from cornea_fenicsx.workflows.run import Job

    if comm.rank == 0:
        elevation_csv(shared_dir / "map.csv")
    comm.barrier()
    topo = {"elevation_csv": str(shared_dir / "map.csv"), "zernike_order": 6, "diameter_mm": 10.6}
    summaries = {}
    for name, scene in (("map", small_scene(topography=topo)), ("biconic", small_scene())):
        summaries[name] = Job(scene, shared_dir / name, comm, quiet=True).run()
    if comm.rank == 0:
        a, b = (summaries[k]["steps"][-1]["apex_displacement_mm"] for k in ("map", "biconic"))
        assert a == pytest.approx(b, rel=1e-6)
        fit = summaries["map"]["geometry_fit"]
        assert fit["zernike_order"] == 6 and fit["anterior_rms_mm"] < 1e-9 and fit["posterior_rms_mm"] < 1e-9
        assert fit["sha256"] == file_sha256(shared_dir / "map.csv")
        assert "geometry_fit" not in summaries["biconic"]


@pytest.mark.parametrize("values, key", [
    ({"elevation_csv": "missing.csv"}, "topography.elevation_csv"),
    ({"elevation_csv": "BAD"}, "topography.elevation_csv"),
    ({"elevation_csv": "HEADER"}, "topography.elevation_csv"),
    ({"elevation_csv": "MAP", "zernike_order": 30}, "topography.zernike_order"),
    ({"elevation_csv": "MAP", "zernike_order": 2.0}, "topography.zernike_order"),
    ({"elevation_csv": "MAP", "diameter_mm": 12.0}, "topography.diameter_mm"),
    ({"elevation_csv": "MAP", "diameter_mm": -1.0}, "topography.diameter_mm"),
    ({"elevation_csv": "MAP", "GEO": 0.6}, "geometry.central_thickness_mm"),
    ({"elevation_csv": "TILTED"}, "mesh.symmetry"),
])
def test_invalid_topography_exit_2_naming_the_key(tmp_path, capsys, values, key):
    elevation_csv(tmp_path / "map.csv")
    elevation_csv(tmp_path / "tilted.csv", tilt=0.01)
    (tmp_path / "bad.csv").write_text("x,y,anterior_z,posterior_z\n0,0,abc,-0.5\n")
    (tmp_path / "header.csv").write_text("x,y,front,back\n0,0,0,-0.5\n")
    names = {"MAP": "map.csv", "BAD": "bad.csv", "HEADER": "header.csv", "TILTED": "tilted.csv"}
    lines = ["[topography]"]
    for k, v in values.items():
        if k == "GEO":
            continue
        v = names.get(v, v)
        lines.append(f"{k} = " + (f'"{v}"' if isinstance(v, str) else repr(v)))
    if "GEO" in values:
        lines += ["[geometry]", f"central_thickness_mm = {values['GEO']}"]
    lines += ["[mesh]", "n_meridian = 8", 'symmetry = "quarter"']
    scene = tmp_path / "s.toml"
    scene.write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main(["check", str(scene)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cornea: error: {key}:") and err.count("\n") == 1, err


def test_asymmetric_map_resolves_auto_to_full(tmp_path):
    elevation_csv(tmp_path / "tilted.csv", tilt=0.01)
    scene = small_scene(topography={"elevation_csv": str(tmp_path / "tilted.csv")}, mesh={"symmetry": "auto"})
    assert scene.resolved_mesh.symmetry == "full"
    elevation_csv(tmp_path / "map.csv")
    scene = small_scene(topography={"elevation_csv": str(tmp_path / "map.csv")}, mesh={"symmetry": "auto"})
    assert scene.resolved_mesh.symmetry == "quarter"


def test_elevation_csv_keys_the_mesh_cache_by_content(tmp_path):
    params = MeshParameters(8, 3, "quarter")
    a = TopographyParameters(str(elevation_csv(tmp_path / "a.csv")))
    b = TopographyParameters(str(elevation_csv(tmp_path / "b.csv")))
    assert cache_key(a.fit(), params) == cache_key(b.fit(), params)
    c = TopographyParameters(str(elevation_csv(tmp_path / "c.csv", CorneaGeometry(central_thickness_mm=0.55))))
    assert cache_key(c.fit(), params) != cache_key(a.fit(), params)
    with pytest.raises(InputError) as err:
        TopographyParameters(str(tmp_path / "nothing.csv"))
    assert err.value.field == "elevation_csv"
