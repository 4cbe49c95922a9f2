"""A dynamic-relaxation iteration that makes ||R|| jump is taken back (solver.py, "Steps taken
back"). From rest at 30 mmHg on the healthy quarter model (26 x 3) the V-cycle mass, built where
the collagen is slack, lets the first steps stretch fibrils into their exponential stiffening:
||R|| jumps ~190x in one iteration, then to ~1e56. Taken back, the one load step converges to
Newton's answer; without take-backs the same step diverges.

The V-cycle here has GAMG's own coarse end (coarsening to 50 equations). With the V-cycle
mass's default coarse end (≤ 400 equations solved exactly) the same step jumps further, to
1e19 at the 4th iteration and to inf at the 10th, past the three take-backs: there the strain
limit, the default, is what converges it (test_dr_step_length.py)."""

import numpy as np
import pytest

from cornea_fenicsx.solvers.dynamic_relaxation import multigrid_mass
from cornea_fenicsx.solvers.dynamic_relaxation import solver as dr_solver
from cornea_fenicsx.solvers.dynamic_relaxation import step_length
from cornea_fenicsx.solvers.dynamic_relaxation.options import DynamicRelaxationOptions
from cornea_fenicsx.solvers.dynamic_relaxation.step_solver import RelaxationStepSolver
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp

IOP = 30.0
# without the strain limit, which keeps these steps short enough not to jump at all
# (test_dr_step_length.py): here the take-backs are the only guard
OPTIONS = DynamicRelaxationOptions(mass="multigrid", rtol=1e-8, strain_limit=0.0)


@pytest.fixture(autouse=True)
def gamg_coarse_end(monkeypatch):
    """The V-cycle mass on GAMG's own coarse end (module docstring)."""
    monkeypatch.setattr(multigrid_mass.MultigridMass, "ksp_options",
                        multigrid_mass.V_CYCLE_GAMG_COARSE_END)


def _relax_from_rest(model):
    model.set_iop_mmHg(IOP)
    with RelaxationStepSolver(model, OPTIONS, predictor=False) as solver:
        return solver.solve_step()


# serial: the jump happens on the serial iterates; under MPI GAMG aggregates per partition and
# the iterates differ (the suite's DR = Newton tests cover 2 ranks)
@pytest.mark.serial
def test_a_jump_is_taken_back_and_the_load_step_converges_to_newtons_answer(small_model):
    reference = small_model(n_meridian=26, symmetry="quarter")
    with NewtonSolver(reference) as newton:
        ramp([IOP], reference.set_iop_mmHg, newton)
    model = small_model(n_meridian=26, symmetry="quarter")
    result = _relax_from_rest(model)
    assert result.converged and result.extra["take_backs"] >= 1, result.reason
    history = result.extra["residual_history"]
    assert max(b / a for a, b in zip(history, history[1:])) > dr_solver.JUMP_FACTOR  # it did jump
    np.testing.assert_allclose(model.apex_displacement_mm(), reference.apex_displacement_mm(), rtol=1e-6)


@pytest.mark.serial
def test_without_take_backs_the_same_step_diverges_and_keeps_its_state(small_model, monkeypatch):
    monkeypatch.setattr(dr_solver, "MAX_TAKE_BACKS", 0)
    model = small_model(n_meridian=26, symmetry="quarter")
    result = _relax_from_rest(model)
    assert not result.converged and result.reason.startswith("diverged") and result.extra["take_backs"] == 0
    assert model.u.x.petsc_vec.norm() == 0.0  # the entry state (rest) is restored


@pytest.mark.serial
def test_the_slow_down_ends_with_a_mass_of_the_state_reached(small_model, monkeypatch):
    """Once ||R|| has halved after the take-back, the V-cycle is rebuilt where the collagen is
    engaged: the step converges in far fewer iterations than with the heavier mass kept (here
    107 against 293)."""
    rebuilt = _relax_from_rest(small_model(n_meridian=26, symmetry="quarter"))
    monkeypatch.setattr(dr_solver, "RECOVERED", 0.0)  # ||R|| never falls below 0: no rebuild
    monkeypatch.setattr(step_length, "SETTLED", 0.0)  # nor after rule (a)'s stiffenings
    kept = _relax_from_rest(small_model(n_meridian=26, symmetry="quarter"))
    assert rebuilt.converged and kept.converged
    assert rebuilt.extra["take_backs"] >= 1 and kept.extra["take_backs"] >= 1
    assert rebuilt.extra["mass_assemblies"] >= 2  # the first, and the one of the state reached
    assert rebuilt.iterations < 0.7 * kept.iterations


def test_jumps_in_a_row_are_each_taken_back_from_the_last_good_iterate():
    """A chain of linear springs whose residual is corrupted at two evaluations: NaN at the
    12th, 1e4 times its value at the 14th. Each is taken back from the iterate the step
    started from (the second jump is measured against the restored norm, not the NaN before
    it), and the solve still ends at K⁻¹F."""
    from petsc4py import PETSc

    from test_dynamic_relaxation import fixed_fixed_chain, gather

    chain = fixed_fixed_chain(PETSc.COMM_WORLD, n=30)
    calls, corrupt = [0], {12: np.nan, 14: 1e4}

    def residual(u, r):
        chain.residual(u, r)
        calls[0] += 1
        if calls[0] in corrupt:
            r.scale(corrupt[calls[0]])

    dr = dr_solver.DynamicRelaxation(residual, chain.tangent, DynamicRelaxationOptions(
        mass="multigrid", rtol=1e-10), PETSc.COMM_WORLD, tangent_matrix=chain.K)
    u = chain.vec()
    result = dr.solve(u, chain.F.norm())
    dr.close()
    assert result.converged and result.take_backs == 2, (result.reason, result.take_backs)
    history = result.residual_history
    assert np.isnan(history[11]) and history[13] > 100 * history[12]  # the two jumps, as evaluated
    u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(30)), chain.load)
    assert np.linalg.norm(gather(u) - u_ref) < 1e-8 * np.linalg.norm(u_ref)
