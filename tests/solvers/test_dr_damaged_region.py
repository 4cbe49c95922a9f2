"""DR's V-cycle on a damaged cornea (`damaged_region_solve`, region_smoother.py): the finest
smoother solves the damaged region exactly. The scene is the keratoconus demo's (d_max = 1, a
5 mm cone 1 mm inferior, clamped limbus) on the half model at N_M = 16, its first three levels.

Without the region solve the bulk-only cone leaves κ(BK) in the hundreds and DR needs 1,261
iterations here; with it 282, and the answer is Newton's, serially and on 2 ranks."""

import numpy as np
import pytest
from mpi4py import MPI

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)
from petsc4py import PETSc

from cornea_fenicsx.constitutive.damage import DamageParameters
from cornea_fenicsx.fem.mesh import create
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters
from cornea_fenicsx.solvers.dynamic_relaxation.multigrid_mass import MultigridMass
from cornea_fenicsx.solvers.dynamic_relaxation.options import DynamicRelaxationOptions
from cornea_fenicsx.solvers.dynamic_relaxation.step_solver import RelaxationStepSolver
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp

CONE = DamageParameters(d_max=1.0, radius_mm=2.5, centre_x_mm=0.0, centre_y_mm=-1.0)
LEVELS = [1.5, 3.0, 4.5]
_MESH = {}


def _model():
    comm = MPI.COMM_WORLD
    if comm.size not in _MESH:
        _MESH[comm.size] = create(CorneaGeometry(), MeshParameters(16, 3, "half"), comm)
    return CorneaModel(_MESH[comm.size], damage=CONE)


def _ramp(solver_of):
    model = _model()
    solver = solver_of(model)
    apex = []
    records = ramp(LEVELS, model.set_iop_mmHg, solver, on_level=lambda rec: apex.append(model.apex_displacement_mm()))
    if hasattr(solver, "close"):
        solver.close()
    return np.array(apex), records, model


@pytest.fixture(scope="module")
def newton_cone():
    return _ramp(NewtonSolver)[0]


def _dr(region: bool):
    options = DynamicRelaxationOptions(mass="multigrid", rtol=1e-8, damaged_region_solve=region)
    return lambda model: RelaxationStepSolver(model, options)


def test_the_damaged_region_is_the_cone():
    """The dofs the V-cycle solves exactly are those of the nodes inside the cone (d > 0)."""
    model = _model()
    dofs = model.damaged_dofs()
    imap = model.V.dofmap.index_map
    lo, hi = 3 * imap.local_range[0], 3 * imap.local_range[1]
    assert np.all((dofs >= lo) & (dofs < hi)) and len(dofs) % 3 == 0
    x = model.V.tabulate_dof_coordinates()[: imap.size_local]
    inside = np.hypot(x[:, 0] - CONE.centre_x_mm, x[:, 1] - CONE.centre_y_mm) < CONE.radius_mm
    assert np.array_equal(np.unique(dofs // 3 - imap.local_range[0]), np.nonzero(inside)[0])
    assert MPI.COMM_WORLD.allreduce(len(dofs)) > 0
    healthy = CorneaModel(_MESH[MPI.COMM_WORLD.size])
    assert len(healthy.damaged_dofs()) == 0


def _v_cycle(model, region: bool):
    K = model.create_matrix()
    nullspace, storage = model.rigid_body_modes()
    mass = MultigridMass(DynamicRelaxationOptions(mass="multigrid", damaged_region_solve=region),
                         model.jacobian, K, nullspace, model.damaged_dofs())
    r = model.create_vector()
    model.residual(model.state, r)
    mass.assemble(model.state, r)
    return mass, K, (nullspace, storage, r)


def _bk_extremes(mass, K, iterations=60):
    """(λ_min, λ_max) of B K by CG-Lanczos preconditioned by the mass's own V-cycle."""
    ksp = PETSc.KSP().create(K.getComm())
    b, x = K.createVecRight(), K.createVecRight()
    rng = PETSc.Random().create(K.getComm())
    try:
        ksp.setType("cg")
        ksp.setOperators(K)
        pc = ksp.getPC()
        pc.setType(PETSc.PC.Type.PYTHON)
        pc.setPythonContext(type("B", (), {"apply": lambda self, pc, r, out: mass.apply_inverse(r, out)})())
        ksp.setComputeSingularValues(True)
        ksp.setTolerances(rtol=1e-30, atol=0.0, max_it=iterations)
        ksp.setNormType(PETSc.KSP.NormType.NONE)
        rng.setSeed(7)
        b.setRandom(rng)
        ksp.solve(b, x)
        emax, emin = ksp.computeExtremeSingularValues()
        return emin * mass.scale, emax * mass.scale  # of B K, B = c M⁻¹
    finally:
        for obj in (ksp, b, x, rng):
            obj.destroy()


def test_the_region_solve_keeps_the_v_cycle_symmetric_and_bounded_and_conditions_it():
    """B stays symmetric with λ_max(BK) ≤ 1 (the bound mass_scale = "bound" relies on), κ(BK)
    falls several-fold, and when the V-cycle is set up again at a new state the region's block
    is the new tangent's."""
    model = _model()
    model.set_iop_mmHg(1.5)
    kappa = {}
    for region in (False, True):
        mass, K, keep = _v_cycle(model, region)
        x, y, bx, by = (K.createVecRight() for _ in range(4))
        rng = PETSc.Random().create(K.getComm())
        x.setRandom(rng)
        y.setRandom(rng)
        mass.apply_inverse(x, bx)
        mass.apply_inverse(y, by)
        assert abs(y.dot(bx) - x.dot(by)) <= 1e-10 * abs(y.dot(bx)), region
        lo, hi = _bk_extremes(mass, K)
        assert hi <= 1.0 + 1e-6, (region, hi)
        kappa[region] = hi / lo
        if region:  # a new tangent: the smoother's block follows it
            state = model.create_vector()
            state.setRandom(rng)
            state.scale(1e-3)
            mass.assemble(state, keep[2])
            state.destroy()
            smoother = mass._ksp.getPC().getMGSmoother(mass._ksp.getPC().getMGLevels() - 1).getPC()
            assert smoother.getType() == "python"
            block, scale = smoother.getPythonContext()._ksp, K.norm()  # (norm: collective)
            (expected,) = K.createSubMatrices([mass.region])  # collective too
            if block is not None:  # the rank holding the region: its factored block is K's
                (ai, aj, av), (bi, bj, bv) = (A.getValuesCSR() for A in (expected, block.getOperators()[0]))
                assert np.array_equal(ai, bi) and np.array_equal(aj, bj)
                assert np.abs(av - bv).max() <= 1e-12 * scale
            expected.destroy()
        mass.close()
        for obj in (K, x, y, bx, by, rng, keep[0], keep[2]):
            obj.destroy()
    assert kappa[True] < 0.25 * kappa[False], kappa


@pytest.mark.serial
def test_the_region_solve_cuts_the_keratoconus_iterations_fourfold(newton_cone):
    """Serially: 282 iterations with the region solve against 1,261 without; both give
    Newton's apex."""
    counts = {}
    for region in (True, False):
        apex, records, _ = _ramp(_dr(region))
        assert np.max(np.abs(apex - newton_cone) / newton_cone) < 1e-6, region
        counts[region] = sum(r.iterations for r in records)
    assert counts[True] < 0.4 * counts[False], counts


def test_dr_with_the_region_solve_agrees_with_newton(newton_cone):
    """Serially and on 2 ranks (a block per rank): Newton's apex at every level, in few
    iterations."""
    apex, records, _ = _ramp(_dr(True))
    assert np.max(np.abs(apex - newton_cone) / newton_cone) < 1e-6
    assert sum(r.iterations for r in records) < 600 * MPI.COMM_WORLD.size
