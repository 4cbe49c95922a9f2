"""Inexact Newton (`solver.newton.linear_tolerance = "eisenstat-walker"`, GMRES + GAMG): the
linear tolerance follows the nonlinear residual, the equilibrium does not move."""

import pytest

from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.newton_options import NewtonOptions
from cornea_fenicsx.solvers.stepping import ramp


def test_eisenstat_walker_sets_the_forcing_term_only_for_the_iterative_solver():
    ew = NewtonOptions(linear_solver="gmres-gamg", linear_tolerance="eisenstat-walker").to_petsc(True)
    assert "snes_ksp_ew" in ew and ew["snes_ksp_ew_rtol0"] == 0.01 and ew["ksp_rtol"] == 1e-10
    assert "snes_ksp_ew" not in NewtonOptions(linear_solver="gmres-gamg").to_petsc(True)
    assert "snes_ksp_ew" not in NewtonOptions(linear_tolerance="eisenstat-walker").to_petsc(True)  # direct
    assert NewtonOptions(linear_solver="gmres-gamg").to_petsc(True)["mg_levels_pc_type"] == "sor"


def _solve(small_model, tolerance):
    """The apex and the Krylov iterations of the ramp, as the steps report them."""
    model = small_model(n_meridian=8, symmetry="quarter")
    with NewtonSolver(model, NewtonOptions(linear_solver="gmres-gamg", linear_tolerance=tolerance)) as solver:
        records = ramp([5.0, 10.0, 15.0], model.set_iop_mmHg, solver)
    krylov = [e["linear_iterations"] for rec in records for e in rec.extra]
    assert len(krylov) == sum(rec.substeps for rec in records)  # every converged sub-step reports
    assert all(sum(e["linear_iterations"] for e in rec.extra) >= rec.iterations for rec in records)
    return model.apex_displacement_mm(), sum(krylov)


def test_inexact_newton_reaches_the_same_equilibrium_with_fewer_krylov_iterations(small_model):
    apex_fixed, krylov_fixed = _solve(small_model, "fixed")
    apex_ew, krylov_ew = _solve(small_model, "eisenstat-walker")
    assert apex_ew == pytest.approx(apex_fixed, rel=1e-9)
    print(f"Krylov iterations: fixed {krylov_fixed}, Eisenstat-Walker {krylov_ew}")
    assert krylov_ew < krylov_fixed
