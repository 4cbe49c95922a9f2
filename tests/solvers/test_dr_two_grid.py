"""DR with the two-grid mass (two_grid_mass.py), which holds no assembled fine tangent: on the
healthy quarter cornea at N_M = 16 (coarse level N_M = 8) through three levels it reaches
Newton + LU's apex, serially and on 2 ranks, and its cycle is a preconditioner as good as the
measurements say (DR's iterations per level within those of the V-cycle mass's ballpark)."""

import numpy as np
import pytest
from mpi4py import MPI

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.fem.grid_transfer import TwoGridLevels, coarse_mesh
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.solvers.dynamic_relaxation.options import DynamicRelaxationOptions
from cornea_fenicsx.solvers.dynamic_relaxation.solver import DynamicRelaxation
from cornea_fenicsx.solvers.dynamic_relaxation.step_solver import RelaxationStepSolver
from cornea_fenicsx.solvers.dynamic_relaxation.two_grid_mass import TwoGridMass
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp

LEVELS = [3.0, 6.0, 9.0]


def _ramp(model, solver):
    apex = []
    records = ramp(LEVELS, model.set_iop_mmHg, solver, on_level=lambda rec: apex.append(model.apex_displacement_mm()))
    solver.close()
    model.close()
    return np.array(apex), records


@pytest.fixture(scope="module")
def quarter(small_mesh):
    return small_mesh(16, 3, "quarter")


@pytest.fixture(scope="module")
def newton_apex(quarter):
    model = CorneaModel(quarter)
    return _ramp(model, NewtonSolver(model))[0]


@pytest.fixture(scope="module")
def two_grid_run(quarter):
    model = CorneaModel(quarter)
    options = DynamicRelaxationOptions(mass="two-grid", rtol=1e-10)
    solver = RelaxationStepSolver(model, options,
                                  two_grid=TwoGridLevels(model, CorneaModel(coarse_mesh(model.cmesh))))
    held = solver._tangent  # no fine tangent matrix: what the mass saves
    return (*_ramp(model, solver), held)


def test_two_grid_dr_reaches_newtons_answer(newton_apex, two_grid_run):
    apex, records, _ = two_grid_run
    assert [r.iop_mmHg for r in records] == LEVELS  # (ramp raises where a level is not reached)
    assert np.allclose(apex, newton_apex, rtol=1e-8, atol=0.0)


def test_no_fine_tangent_is_assembled(two_grid_run):
    _, _, held = two_grid_run
    assert held is None


def test_the_cycle_preconditions(two_grid_run):
    """Mesh-independent κ(BK) ~20 gives DR ~50-100 iterations a level (the V-cycle mass takes
    ~60-150 here); a cycle that did not precondition (the column blocks alone: κ ~10³) would
    take many hundreds."""
    _, records, _ = two_grid_run
    iterations = [r.iterations for r in records]
    assert max(iterations) < 300, iterations


def test_the_coarse_level_is_required():
    with pytest.raises(InputError, match="two_grid"):
        DynamicRelaxation(lambda u, r: None, None, DynamicRelaxationOptions(mass="two-grid"), MPI.COMM_WORLD)


def test_every_mass_sets_the_cycle_up_again(quarter):
    """A new mass (a new state) re-estimates the Chebyshev interval on the new tangent (fine
    products during the set-up) and rebuilds the coarse tangent at the injected state: the
    first version kept the first mass's interval for the whole run."""
    model = CorneaModel(quarter)
    levels = TwoGridLevels(model, CorneaModel(coarse_mesh(model.cmesh)))
    products = []
    mult = levels.fine.mult
    levels.fine.mult = lambda w, y: (products.append(1), mult(w, y))
    mass = TwoGridMass(DynamicRelaxationOptions(mass="two-grid"), levels)
    u, r = model.create_vector(), model.create_vector()
    coarse_norms, counts = [], []
    try:
        for iop in (5.0, 20.0):
            model.set_iop_mmHg(iop)
            model.residual(u, r)
            products.clear()
            mass.assemble(u, r)
            counts.append(len(products))
            coarse_norms.append(mass.K.norm())
    finally:
        mass.close()
        levels.close()
        for v in (u, r):
            v.destroy()
        model.close()
    assert all(c >= 5 for c in counts), counts
    assert coarse_norms[0] != coarse_norms[1]  # the follower IOP's share of the coarse tangent
