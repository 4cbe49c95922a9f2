"""PETSc objects and options have an owner: each solver reads its own options under its own
prefix, leaves none in the global database, and destroys what it created on close()."""

from petsc4py import PETSc

from cornea_fenicsx.solvers import petsc_options
from cornea_fenicsx.solvers.dynamic_relaxation.options import DynamicRelaxationOptions
from cornea_fenicsx.solvers.dynamic_relaxation.step_solver import RelaxationStepSolver
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.newton_options import NewtonOptions


def test_a_solvers_petsc_options_do_not_leak_into_the_next(small_model):
    model = small_model(n_meridian=6)
    first = NewtonSolver(model, NewtonOptions(petsc_options={"snes_max_fail": 3, "ksp_error_if_not_converged": 1}))
    second = NewtonSolver(model, NewtonOptions())
    try:
        assert first.prefix != second.prefix
        assert first.snes.getMaxStepFailures() == 3                   # the first saw its options
        assert first.snes.getKSP().getErrorIfNotConverged()
        assert second.snes.getMaxStepFailures() != 3                  # the second did not
        assert not second.snes.getKSP().getErrorIfNotConverged()
        model.set_iop_mmHg(2.0)
        assert first.solve_step().converged
        assert petsc_options.present(first.prefix) == petsc_options.present(second.prefix) == []
        assert not [k for k in PETSc.Options().getAll() if k.startswith("cornea_")]
    finally:
        first.close()
        second.close()
    assert first.snes is None and first.J is None


def test_scoped_options_are_removed_even_when_the_block_raises():
    prefix = petsc_options.unique_prefix("probe")
    try:
        with petsc_options.scoped(prefix, {"ksp_type": "cg"}):
            assert petsc_options.present(prefix) == [prefix + "ksp_type"]
            raise RuntimeError("inside")
    except RuntimeError:
        pass
    assert petsc_options.present(prefix) == []


def test_dynamic_relaxation_destroys_its_vectors_and_mass(small_model):
    model = small_model(n_meridian=6)
    solver = RelaxationStepSolver(model, DynamicRelaxationOptions(mass="block", mass_scale="lanczos"))
    model.set_iop_mmHg(1.0)
    assert solver.solve_step().converged
    x = solver.x
    solver.close()
    assert x.handle == 0 and solver.x is None and solver.dr.mass is None


def test_multigrid_dr_destroys_its_ksp_and_leaves_no_options(small_model):
    model = small_model(n_meridian=6)
    solver = RelaxationStepSolver(model, DynamicRelaxationOptions(
        mass="multigrid", mass_scale="lanczos", damping="spectral"))
    model.set_iop_mmHg(1.0)
    assert solver.solve_step().iterations > 0  # converged or not (docs/dynamic-relaxation.md)
    mass = solver.dr.fictitious_mass
    ksp = mass._ksp
    assert ksp.getPC().getType() == "gamg"
    assert petsc_options.present(mass.prefix) == []  # set only while PETSc reads them
    solver.close()
    assert ksp.handle == 0 and mass._ksp is None and solver._nullspace is None
