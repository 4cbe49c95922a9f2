"""Keratoconus damage field and the VB model on the cornea."""

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.constitutive.damage import DamageParameters
from cornea_fenicsx.errors import InputError
from cornea_fenicsx.workflows.factories import make_solver
from cornea_fenicsx.workflows.scene_io import load_scene
from cornea_fenicsx.solvers.stepping import ramp

SMALL = ["mesh.n_meridian=10", "loading.iop_mmHg=[5.0, 10.0]", "mesh.symmetry=\"auto\""]


def _curve(small_model, scene_file, overrides):
    scene = load_scene(scene_file, SMALL + overrides)
    model = small_model(scene=scene)
    out = []
    with make_solver(scene, model) as solver:
        ramp(scene.loading.levels(), model.set_iop_mmHg, solver,
             on_level=lambda rec: out.append(model.apex_displacement_mm()))
    return np.array(out), model


def test_damage_field_values():
    d = DamageParameters(d_max=0.8, radius_mm=2.5)
    np.testing.assert_allclose(d.at(np.array([0.0, 0.0, 0.0, 2.5, 1.0]), np.array([-1.0, 0.25, 1.5, -1.0, 0.0])),
                               [0.8, 0.8 * (1 - 1.25**2 / 6.25), 0.0, 0.0, 0.8 * (1 - 2 / 6.25)])
    with pytest.raises(InputError):
        DamageParameters(d_max=1.5)


def test_damage_function_on_mesh_has_the_field_values(small_model):
    scene = load_scene("demos/keratoconus.toml", SMALL)
    model = small_model(scene=scene)
    d = model.damage_function()
    X = d.function_space.tabulate_dof_coordinates()
    np.testing.assert_allclose(d.x.array, scene.damage.at(X[:, 0], X[:, 1]), atol=1e-14)
    assert MPI.COMM_WORLD.allreduce(d.x.array.max(initial=0), op=MPI.MAX) > 0.5


def test_zero_damage_reproduces_healthy_exactly_and_damage_softens(small_model):
    healthy, _ = _curve(small_model, "demos/healthy-inflation.toml", [])
    zero, _ = _curve(small_model, "demos/keratoconus.toml", ["damage.d_max=0.0"])
    if MPI.COMM_WORLD.size == 1:
        np.testing.assert_array_equal(zero, healthy)
    else:  # parallel reductions (MUMPS, off-rank COO sums) may differ in the last bit between runs
        np.testing.assert_allclose(zero, healthy, rtol=1e-12)
    cone, model = _curve(small_model, "demos/keratoconus.toml", [])
    assert model.cmesh.params.symmetry == "half"
    assert np.all(cone > healthy * 1.05)


@pytest.mark.slow
def test_vb_keratoconus_reaches_15_and_is_stiffer_than_cm(small_model):
    # VB was matched to CM at the scenes' own mesh (N_M = 26): CM's stiffness depends on the
    # mesh by design (shape factor), so the comparison is made there
    levels = ["loading.iop_mmHg=[7.5, 15.0]", "mesh.n_meridian=26"]
    vb, model = _curve(small_model, "demos/keratoconus-vb.toml", levels)
    cm, _ = _curve(small_model, "demos/keratoconus.toml", levels)
    assert model.params.kind == "variance-based" and np.all(np.diff(vb) > 0)
    assert cm[-1] > vb[-1]  # paper §3.3: CM is more compliant with keratoconus


def test_keratoconus_cone_and_thinnest_point_lie_at_the_damage(small_model):
    from cornea_fenicsx.analysis.clinical import clinical_report

    scene = load_scene("demos/keratoconus.toml", ["mesh.n_meridian=16", "loading.iop_mmHg=[7.5, 15.0]",
                                                   "mesh.symmetry=\"auto\""])
    model = small_model(scene=scene)
    with make_solver(scene, model) as solver:
        ramp(scene.loading.levels(), model.set_iop_mmHg, solver)
    disp = model.gather_displacement()
    if MPI.COMM_WORLD.rank == 0:
        report = clinical_report(model.cmesh.grid, disp, damaged=True)
        centre = np.array([scene.damage.centre_x_mm, scene.damage.centre_y_mm])
        cone = report["cone"]
        assert np.hypot(cone["x_mm"] - centre[0], cone["y_mm"] - centre[1]) < 0.75, cone
        assert cone["power_rise_D"] > 2.0
        kmax = report["final"]["kmax"]
        assert np.hypot(kmax["x_mm"] - centre[0], kmax["y_mm"] - centre[1]) < 1.0, kmax
        thin = report["final"]["thinnest"]
        assert np.hypot(thin["x_mm"] - centre[0], thin["y_mm"] - centre[1]) < 0.75, thin
        assert thin["thickness_mm"] < report["reference"]["thinnest"]["thickness_mm"] - 0.01
