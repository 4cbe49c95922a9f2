"""Inexact Newton (`solver.newton.linear_tolerance = "eisenstat-walker"`, GMRES + GAMG): the
linear tolerance follows the nonlinear residual, the equilibrium does not move."""

import pytest

from cornea_fenicsx.errors import InputError

from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.newton_options import NewtonOptions
from cornea_fenicsx.solvers.stepping import ramp


def test_eisenstat_walker_sets_the_forcing_term_only_for_the_iterative_solver():
    ew = NewtonOptions(linear_solver="gmres-gamg", linear_tolerance="eisenstat-walker").to_petsc(True)
    assert "snes_ksp_ew" in ew and ew["snes_ksp_ew_rtol0"] == 0.01 and ew["ksp_rtol"] == 1e-3
    assert "snes_ksp_ew" not in NewtonOptions(linear_solver="gmres-gamg").to_petsc(True)
    assert "snes_ksp_ew" not in NewtonOptions(linear_tolerance="eisenstat-walker").to_petsc(True)  # direct
    assert NewtonOptions(linear_solver="gmres-gamg").to_petsc(True)["mg_levels_pc_type"] == "sor"


def _solve(small_model, tolerance, linear_rtol=1e-3):
    """The apex and the Krylov iterations of the ramp, as the steps report them."""
    model = small_model(n_meridian=8, symmetry="quarter")
    options = NewtonOptions(linear_solver="gmres-gamg", linear_tolerance=tolerance, linear_rtol=linear_rtol)
    with NewtonSolver(model, options) as solver:
        records = ramp([5.0, 10.0, 15.0], model.set_iop_mmHg, solver)
    krylov = [e["linear_iterations"] for rec in records for e in rec.extra]
    assert len(krylov) == sum(rec.substeps for rec in records)  # every converged sub-step reports
    assert all(sum(e["linear_iterations"] for e in rec.extra) >= rec.iterations for rec in records)
    return model.apex_displacement_mm(), sum(krylov)


def test_inexact_newton_reaches_the_same_equilibrium_with_fewer_krylov_iterations(small_model):
    """Against every linear system solved to 1e-10 (the default is a fixed 1e-3, which measured
    faster than Eisenstat-Walker on the large meshes: docs/performance.md)."""
    apex_fixed, krylov_fixed = _solve(small_model, "fixed", linear_rtol=1e-10)
    apex_ew, krylov_ew = _solve(small_model, "eisenstat-walker")
    assert apex_ew == pytest.approx(apex_fixed, rel=1e-9)
    print(f"Krylov iterations: fixed {krylov_fixed}, Eisenstat-Walker {krylov_ew}")
    assert krylov_ew < krylov_fixed


def test_the_fixed_linear_tolerance_is_linear_rtol_and_validated():
    assert NewtonOptions(linear_solver="gmres-gamg").to_petsc(True)["ksp_rtol"] == 1e-3
    assert NewtonOptions(linear_solver="gmres-gamg", linear_rtol=1e-8).to_petsc(True)["ksp_rtol"] == 1e-8
    for bad in (0.0, 1.0, -1e-3, "1e-3", True):
        with pytest.raises(InputError, match="linear_rtol"):
            NewtonOptions(linear_rtol=bad)


def test_a_loose_linear_tolerance_reaches_the_tight_ones_equilibrium(small_model):
    """Newton's own tolerance sets the answer: GMRES to 1e-3 or to 1e-10 per iteration, the
    apex agrees to 1e-9 (relative)."""
    apexes = {}
    for rtol in (1e-3, 1e-10):
        model = small_model(n_meridian=8, symmetry="quarter")
        with NewtonSolver(model, NewtonOptions(linear_solver="gmres-gamg", linear_rtol=rtol)) as solver:
            ramp([5.0, 15.0], model.set_iop_mmHg, solver)
        apexes[rtol] = model.apex_displacement_mm()
    assert apexes[1e-3] == pytest.approx(apexes[1e-10], rel=1e-9)
