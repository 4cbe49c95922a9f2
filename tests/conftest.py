"""Shared fixtures. Tests marked `serial` are skipped under MPI with more than one rank.

Layout, by the layer under test: unit/ (pure numpy: geometry, constitutive, microstructure,
analysis), fem/ (dolfinx forms, model, truss assembly), solvers/, workflows/ (scenes, runs,
unload, calibration), cli/ (the `cornea` command line, in subprocesses)."""

import sys
from pathlib import Path

import pytest

import cornea_fenicsx  # noqa: F401  (orders MPI before dolfinx)
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).parent))  # tests/_cli.py for the cli/ tests

SMALL_MESH = {"n_meridian": 8, "n_layers": 3}


def pytest_collection_modifyitems(config, items):
    if MPI.COMM_WORLD.size == 1:
        return
    skip = pytest.mark.skip(reason="makes no sense in parallel")
    for item in items:
        if "serial" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def comm():
    return MPI.COMM_WORLD


@pytest.fixture(scope="session")
def small_mesh():
    """factory(n_meridian=8, n_layers=3, symmetry='full', geometry=None, comm=None): a cornea
    mesh on `comm` (COMM_WORLD by default), built once per distinct arguments in the session
    (meshes are never modified by the tests that share them; `fem.mesh.with_nodes` users build
    their own)."""
    from cornea_fenicsx.fem.mesh import create
    from cornea_fenicsx.geometry.biconic import CorneaGeometry
    from cornea_fenicsx.geometry.grid import MeshParameters

    cache = {}

    def factory(n_meridian=8, n_layers=3, symmetry="full", geometry=None, comm=None):
        comm = MPI.COMM_WORLD if comm is None else comm
        geometry = CorneaGeometry() if geometry is None else geometry
        key = (n_meridian, n_layers, symmetry, geometry, comm.py2f())
        if key not in cache:
            cache[key] = create(geometry, MeshParameters(n_meridian, n_layers, symmetry), comm)
        return cache[key]

    return factory


def _model_factory(small_mesh, built):
    from cornea_fenicsx.constitutive.damage import DamageParameters
    from cornea_fenicsx.constitutive.materials import Materials
    from cornea_fenicsx.fem.model import CorneaModel
    from cornea_fenicsx.fem.parameters import ModelParameters

    def factory(kind="coupled", element="q1", limbus="clamped", materials=None, damage=None,
                scene=None, **mesh):
        if scene is not None:
            model = _scene_model(small_mesh, scene, kind, element, limbus, materials, damage, mesh)
        else:
            model = CorneaModel(small_mesh(**mesh), materials or Materials(), ModelParameters(kind, element),
                                limbus=limbus, damage=damage or DamageParameters())
        built.append(model)
        return model

    return factory


def _scene_model(small_mesh, scene, kind, element, limbus, materials, damage, mesh):
    """workflows.factories.build_model(scene, COMM_WORLD) on the session's shared mesh when the
    scene's mesh is a plain biconic one (else on a mesh of its own)."""
    from cornea_fenicsx.geometry.biconic import CorneaGeometry
    from cornea_fenicsx.geometry.grid import MeshParameters
    from cornea_fenicsx.workflows.factories import build_model
    from cornea_fenicsx.workflows.reference import scene_geometry

    if mesh or (kind, element, limbus, materials, damage) != ("coupled", "q1", "clamped", None, None):
        raise TypeError("small_model(scene=...) takes the model, mesh and loading from the scene")
    m, geometry = scene.resolved_mesh, scene_geometry(scene)
    cmesh = None
    if type(geometry) is CorneaGeometry and m == MeshParameters(m.n_meridian, m.n_layers, m.symmetry):
        cmesh = small_mesh(m.n_meridian, m.n_layers, m.symmetry, geometry=geometry)
    return build_model(scene, MPI.COMM_WORLD, cmesh=cmesh)


@pytest.fixture
def small_model(small_mesh):
    """factory(kind='coupled', element='q1', limbus='clamped', materials=None, damage=None,
    scene=None, **mesh): a fresh CorneaModel on a shared small mesh (`mesh` as for small_mesh);
    closed after the test. With scene= (a validated Scene) it is the scene's model
    (workflows.factories.build_model), on the shared mesh of the scene's resolved mesh."""
    built = []
    yield _model_factory(small_mesh, built)
    for model in built:
        model.close()


@pytest.fixture(scope="module")
def module_model(small_mesh):
    """small_model for module-scoped fixtures: the models live until the module's last test."""
    built = []
    yield _model_factory(small_mesh, built)
    for model in built:
        model.close()


@pytest.fixture
def scene_factory(tmp_path):
    """factory(text="[loading]" + newline, name='scene.toml', overrides=()) -> (path, Scene): a
    scene file written into the test's tmp_path and validated (the default text gives the
    default scene; an empty file is refused)."""
    from cornea_fenicsx.workflows.scene_io import load_scene

    def factory(text: str = "[loading]\n", name: str = "scene.toml", overrides=()):
        path = tmp_path / name
        path.write_text(text)
        return path, load_scene(path, list(overrides))

    return factory
