"""CorneaModel.load_vector (f = −∂R/∂p, the arc-length solver's load per unit IOP) and
set_load_parameter: f is the finite difference of the residual in the load parameter at a
deformed state, zero in the Dirichlet rows, the same at any p (R is linear in p) and a follower
load's (it changes with the state)."""

import numpy as np
import pytest

from cornea_fenicsx.fem.parameters import MMHG_TO_MPA
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp


def _difference_quotient(model, x, p, delta):
    """(R(x; p) − R(x; p + δ))/δ."""
    r0, r1 = model.create_vector(), model.create_vector()
    model.set_load_parameter(p)
    model.residual(x, r0)
    model.set_load_parameter(p + delta)
    model.residual(x, r1)
    r0.axpy(-1.0, r1)
    r0.scale(1.0 / delta)
    r1.destroy()
    model.set_load_parameter(p)
    return r0


def _smooth_displacement(model, amplitude=0.02):
    X = model.V.tabulate_dof_coordinates()
    u = amplitude * np.stack([np.sin(X[:, 1]) * X[:, 2], np.cos(X[:, 0]) * X[:, 1], X[:, 0] * X[:, 1] / 5], 1)
    model.u.x.array[:] = u.ravel()
    model.u.x.array[model.bc_dofs] = 0.0


def _check(model, p):
    x = model.state.copy()
    f = model.create_vector()
    model.load_vector(x, f)
    fd = _difference_quotient(model, x, p, delta=0.1 * p)
    err = fd.copy()
    err.axpy(-1.0, f)
    rel = err.norm() / f.norm()
    assert f.norm() > 0 and rel < 1e-6, rel
    n_owned = model.V.dofmap.index_map.size_local * model.V.dofmap.index_map_bs
    owned_bc = model.bc_dofs[model.bc_dofs < n_owned]
    assert np.all(f.getArray()[owned_bc] == 0.0)
    # R is linear in p: the same f at another load
    model.set_load_parameter(0.0)
    g = model.create_vector()
    model.load_vector(x, g)
    g.axpy(-1.0, f)
    assert g.norm() <= 1e-14 * f.norm()
    for v in (x, f, fd, err, g):
        v.destroy()
    return rel


def test_load_vector_at_a_newton_state(small_model):
    """At the equilibrium at 5 mmHg of the coupled quarter model (symmetry planes: Dirichlet rows)."""
    model = small_model(n_meridian=6, symmetry="quarter")
    with NewtonSolver(model) as solver:
        ramp([5.0], model.set_iop_mmHg, solver)
    assert model.apex_displacement_mm() > 0.01
    p = model.load_parameter
    assert p == pytest.approx(5.0 * MMHG_TO_MPA)
    rel = _check(model, p)
    assert rel < 1e-8  # (linear in p: round-off only)
    # a follower load: f at the deformed state differs from the reference one
    f_def, f_ref, zero = model.create_vector(), model.create_vector(), model.create_vector()
    model.load_vector(model.state, f_def)
    zero.set(0.0)
    model.load_vector(zero, f_ref)
    f_ref.axpy(-1.0, f_def)
    assert f_ref.norm() > 1e-4 * f_def.norm()
    for v in (f_def, f_ref, zero):
        v.destroy()


@pytest.mark.parametrize("limbus", ["clamped", "roller"])
def test_load_vector_at_a_smooth_displacement(small_model, limbus):
    model = small_model(kind="ecm-only", n_meridian=6, symmetry="half", limbus=limbus)
    _smooth_displacement(model)
    model.set_load_parameter(15.0 * MMHG_TO_MPA)
    assert model.load_parameter == 15.0 * MMHG_TO_MPA
    _check(model, model.load_parameter)
