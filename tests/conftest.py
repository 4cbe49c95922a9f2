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
    """factory(n_meridian=8, n_layers=3, symmetry='full', geometry=None): a cornea mesh on
    COMM_WORLD, built once per distinct arguments in the session (meshes are never modified
    by the tests that share them; `fem.mesh.with_nodes` users build their own)."""
    from cornea_fenicsx.fem.mesh import create
    from cornea_fenicsx.geometry.biconic import CorneaGeometry
    from cornea_fenicsx.geometry.grid import MeshParameters

    cache = {}

    def factory(n_meridian=8, n_layers=3, symmetry="full", geometry=None):
        key = (n_meridian, n_layers, symmetry, geometry)
        if key not in cache:
            cache[key] = create(geometry or CorneaGeometry(), MeshParameters(n_meridian, n_layers, symmetry),
                                MPI.COMM_WORLD)
        return cache[key]

    return factory


@pytest.fixture
def small_model(small_mesh):
    """factory(kind='coupled', element='q1', limbus='clamped', materials=None, damage=None,
    **mesh): a fresh CorneaModel on a shared small mesh; closed after the test."""
    from cornea_fenicsx.constitutive.damage import DamageParameters
    from cornea_fenicsx.constitutive.materials import Materials
    from cornea_fenicsx.fem.model import CorneaModel
    from cornea_fenicsx.fem.parameters import ModelParameters

    built = []

    def factory(kind="coupled", element="q1", limbus="clamped", materials=None, damage=None, **mesh):
        model = CorneaModel(small_mesh(**mesh), materials or Materials(), ModelParameters(kind, element),
                            limbus=limbus, damage=damage or DamageParameters())
        built.append(model)
        return model

    yield factory
    for model in built:
        model.close()


@pytest.fixture
def scene_factory(tmp_path):
    """factory(text='', name='scene.toml', overrides=()) -> (path, Scene): a scene file written
    into the test's tmp_path and validated."""
    from cornea_fenicsx.workflows.scene_io import load_scene

    def factory(text: str = "", name: str = "scene.toml", overrides=()):
        path = tmp_path / name
        path.write_text(text)
        return path, load_scene(path, list(overrides))

    return factory
