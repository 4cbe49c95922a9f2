"""The assembled tangent's asymmetry ||J - J^T||_F / ||J||_F at a deformed, loaded state, and
`CorneaModel.tangent_is_symmetric` (which lets Newton factor J as LDLᵀ) agreeing with it:
symmetric <=> asymmetry < 1e-10.

Measured (N_M = 8, N_L = 3, 15 mmHg; serial and mpirun -n 2 alike):

| model | state | clamped | pinned | roller |
|---|---|---|---|---|
| coupled, full and quarter | Newton-converged at 5, 10, 15 mmHg | 1.3e-16 | 1.3e-16 | 4.8e-6 |
| ecm-only, full/half/quarter | smooth displacement | 1.3e-16 | 1.3e-16 | 4.8e-6 |
| variance-based, full/half/quarter | smooth displacement | 1.5e-16 | 2e-16 | 4.8e-6 |

Round-off where the loaded posterior surface's boundary is fixed (clamped, pinned: the follower
IOP load is conservative), not where it slides (roller). The coupled model is measured at
equilibrium states: at an arbitrary smooth displacement its trusses' exponential stiffness
dominates ||J|| (the roller's ratio fell to 8e-11 on the quarter model, too near the line)."""

import numpy as np
import pytest
from petsc4py import PETSc

from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.newton_options import NewtonOptions
from cornea_fenicsx.solvers.stepping import ramp

LIMBUS = ("clamped", "pinned", "roller")
SYMMETRIC_BELOW = 1e-10


def asymmetry(model) -> float:
    """||J - J^T||_F / ||J||_F of the tangent at the model's current state and load."""
    J = model.create_matrix()
    model.jacobian(model.state, J)
    D = J.copy()
    D.transpose()
    D.axpy(-1.0, J)
    ratio = D.norm(PETSc.NormType.FROBENIUS) / J.norm(PETSc.NormType.FROBENIUS)
    J.destroy()
    D.destroy()
    return ratio


def _smooth_displacement(model, amplitude=0.02):
    """A smooth field of the reference coordinates (the same on any partition), zero on the
    Dirichlet dofs (limbus and symmetry planes): a state Newton could reach."""
    X = model.V.tabulate_dof_coordinates()  # per node of the element (q2: edge and face nodes too)
    u = amplitude * np.stack([np.sin(X[:, 1]) * X[:, 2], np.cos(X[:, 0]) * X[:, 1], X[:, 0] * X[:, 1] / 5], 1)
    model.u.x.array[:] = u.ravel()
    model.u.x.array[model.bc_dofs] = 0.0


def _check(model, ratio):
    assert np.isfinite(ratio)
    assert (ratio < SYMMETRIC_BELOW) == model.tangent_is_symmetric, f"{model.limbus}: asymmetry {ratio:.2e}"
    if model.tangent_is_symmetric:
        assert ratio < 1e-13  # round-off, far below the line
    else:
        assert ratio > 1e-7   # and the roller's far above it


@pytest.mark.parametrize("symmetry", ["full", "quarter"])
@pytest.mark.parametrize("limbus", LIMBUS)
def test_coupled_tangent_at_equilibrium(small_model, limbus, symmetry):
    model = small_model(n_meridian=8, limbus=limbus, symmetry=symmetry)
    with NewtonSolver(model, NewtonOptions(linear_solver="lu")) as solver:
        ramp([5.0, 10.0, 15.0], model.set_iop_mmHg, solver)
    assert model.apex_displacement_mm() > 0.05
    _check(model, asymmetry(model))


@pytest.mark.parametrize("symmetry", ["full", "half", "quarter"])
@pytest.mark.parametrize("limbus", LIMBUS)
@pytest.mark.parametrize("kind", ["ecm-only", "variance-based"])
def test_continuum_tangent_at_a_smooth_displacement(small_model, kind, limbus, symmetry):
    model = small_model(kind=kind, n_meridian=8, limbus=limbus, symmetry=symmetry)
    _smooth_displacement(model)
    model.set_iop_mmHg(15.0)
    _check(model, asymmetry(model))


@pytest.mark.parametrize("limbus", LIMBUS)
@pytest.mark.parametrize("element", ["q1-sri", "q2"])
def test_other_elements_agree(small_model, element, limbus):
    model = small_model(kind="ecm-only", element=element, n_meridian=6, limbus=limbus, symmetry="quarter")
    _smooth_displacement(model)
    model.set_iop_mmHg(15.0)
    _check(model, asymmetry(model))


def test_unloaded_tangent_is_symmetric_for_every_limbus(small_model):
    """At p = 0 the load has no tangent: J is symmetric even with the roller (the property
    speaks for every load, so it stays False there)."""
    for limbus in LIMBUS:
        model = small_model(n_meridian=8, limbus=limbus, symmetry="quarter")
        assert asymmetry(model) < 1e-13
