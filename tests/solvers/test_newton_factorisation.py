"""Newton's direct solver: LDLᵀ (MUMPS Cholesky, symmetric indefinite, METIS ordering) where the
model's tangent is symmetric, LU where it is not (`linear_solver = 'direct'`, the default);
'lu' is LU always, 'ldlt' is refused on a tangent that is not symmetric."""

import pytest

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.newton_options import NewtonOptions
from cornea_fenicsx.solvers.stepping import ramp

LDLT = {"ksp_type": "preonly", "pc_type": "cholesky", "pc_factor_mat_solver_type": "mumps", "mat_mumps_icntl_7": 5}


def _subset(opts, keys):
    return {k: opts.get(k) for k in keys}


def test_options_follow_the_tangent_symmetry():
    assert NewtonOptions().linear_solver == "direct"
    assert _subset(NewtonOptions().to_petsc(True), LDLT) == LDLT
    lu = NewtonOptions().to_petsc(False)
    assert lu["pc_type"] == "lu" and lu["pc_factor_mat_solver_type"] == "mumps" and "mat_mumps_icntl_7" not in lu
    for symmetric in (True, False):
        assert NewtonOptions(linear_solver="lu").to_petsc(symmetric) == lu  # 'lu' is LU always
        assert NewtonOptions(linear_solver="gmres-gamg").to_petsc(symmetric)["pc_type"] == "gamg"
    assert _subset(NewtonOptions(linear_solver="ldlt").to_petsc(True), LDLT) == LDLT
    # the scene's petsc_options still override
    opts = NewtonOptions(petsc_options={"pc_type": "lu", "mat_mumps_icntl_7": 2}).to_petsc(True)
    assert opts["pc_type"] == "lu" and opts["mat_mumps_icntl_7"] == 2


def test_ldlt_on_a_tangent_that_is_not_symmetric_is_refused():
    with pytest.raises(InputError) as err:
        NewtonOptions(linear_solver="ldlt").to_petsc(False)
    assert err.value.field == "solver.newton.linear_solver"
    assert "'ldlt' needs a symmetric tangent" in str(err.value)


def test_newton_solver_refuses_ldlt_with_the_roller_limbus(small_model):
    model = small_model(n_meridian=6, symmetry="quarter", limbus="roller")
    assert not model.tangent_is_symmetric
    with pytest.raises(InputError, match="solver.newton.linear_solver: 'ldlt' needs a symmetric tangent"):
        NewtonSolver(model, NewtonOptions(linear_solver="ldlt"))


def test_a_scene_with_ldlt_and_the_roller_limbus_is_refused(scene_factory):
    """At validation (cornea check and run exit 2), before any mesh is built."""
    with pytest.raises(InputError, match="solver.newton.linear_solver: 'ldlt' needs a symmetric tangent"):
        scene_factory('[mesh]\nn_meridian = 6\nn_layers = 3\nsymmetry = "quarter"\n'
                      '[loading]\nlimbus = "roller"\n[solver.newton]\nlinear_solver = "ldlt"\n')
    _, scene = scene_factory('[loading]\nlimbus = "pinned"\n[solver.newton]\nlinear_solver = "ldlt"\n')
    assert scene.solver.newton.linear_solver == "ldlt"


@pytest.mark.parametrize("limbus, pc", [("clamped", "cholesky"), ("pinned", "cholesky"), ("roller", "lu")])
def test_direct_picks_ldlt_where_the_tangent_is_symmetric(small_model, limbus, pc):
    model = small_model(n_meridian=6, symmetry="quarter", limbus=limbus)
    with NewtonSolver(model) as solver:
        assert solver.snes.getKSP().getPC().getType() == pc
        model.set_iop_mmHg(5.0)
        assert solver.solve_step().converged
        pc_obj = solver.snes.getKSP().getPC()
        assert pc_obj.getType() == pc and pc_obj.getFactorSolverType() == "mumps"
        if pc == "cholesky":
            assert pc_obj.getFactorMatrix().getMumpsIcntl(7) == 5  # METIS


def _run(model, linear_solver):
    """(apex per level, Newton iterations per level, MUMPS factor entries, flops per factorisation)."""
    apex, iterations = [], []
    with NewtonSolver(model, NewtonOptions(linear_solver=linear_solver)) as solver:
        ramp([5.0, 10.0, 15.0], model.set_iop_mmHg, solver,
             on_level=lambda rec: (apex.append(model.apex_displacement_mm()), iterations.append(rec.iterations)))
        F = solver.snes.getKSP().getPC().getFactorMatrix()
        entries = F.getMumpsInfog(29)  # INFOG(29): entries in the factors (negative: millions)
        entries = -entries * 1e6 if entries < 0 else entries
        flops = F.getMumpsRinfog(3)    # RINFOG(3): flops of the (last) elimination
    return apex, iterations, entries, flops


def test_ldlt_and_lu_give_the_same_run(small_model):
    """A small coupled healthy run to 15 mmHg: the same apex to 1e-12 mm and the same Newton
    iterations at every level; LDLᵀ with fewer factor entries and flops than LU."""
    lu = _run(small_model(n_meridian=8, symmetry="full"), "lu")
    ldlt = _run(small_model(n_meridian=8, symmetry="full"), "ldlt")
    direct = _run(small_model(n_meridian=8, symmetry="full"), "direct")
    assert ldlt[0] == pytest.approx(lu[0], abs=1e-12, rel=0)
    assert ldlt[1] == lu[1]
    assert direct[0] == pytest.approx(ldlt[0], abs=1e-12, rel=0)  # (bitwise only serially)
    assert direct[1:] == ldlt[1:]  # 'direct' is LDLᵀ here: the same iterations and factor
    assert ldlt[2] < 0.7 * lu[2] and ldlt[3] < 0.7 * lu[3], f"LDLT {ldlt[2:]}, LU {lu[2:]}"
