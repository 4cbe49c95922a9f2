"""DR's step-length guards (step_length.py): the strain limit, and a new mass once a stiffening
transient has settled.

From rest at 30 mmHg on the healthy quarter model the V-cycle mass's first steps stretch
fibrils into their exponential stiffening; without a guard ||R|| jumps ~1e56-fold
(test_dr_take_back.py). With the strain limit those steps are shortened and no step needs to
be taken back. On the keratoconus cone the first level's transient makes rule (a) stiffen the
mass; once it has settled a new mass of the state reached converges the tail faster."""

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.fem.mesh import create
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters
from cornea_fenicsx.solvers.dynamic_relaxation import solver as dr_solver
from cornea_fenicsx.solvers.dynamic_relaxation import step_length
from cornea_fenicsx.solvers.dynamic_relaxation.options import STRAIN_LIMIT, DynamicRelaxationOptions
from cornea_fenicsx.solvers.dynamic_relaxation.step_solver import RelaxationStepSolver
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp

from test_dr_damaged_region import CONE


def _local_stretches(model, x):
    model.set_state(x)
    return model.trusses.stretch_and_force(model.u.x.array)[0]


def test_the_limited_fraction_brings_the_largest_stretch_change_to_the_limit(small_model):
    """Against the stretches of x and x + dx computed by the truss assembler itself, on every
    rank's trusses (the maximum is collective): α = limit / max |Δλ| where that exceeds the
    limit, else 1; and a step too short to matter by its ∞-norm bound is not examined."""
    model = small_model(n_meridian=16, symmetry="quarter")
    rng = np.random.default_rng(7)
    x, dx, moved = model.create_vector(), model.create_vector(), model.create_vector()
    x.setArray(0.01 * rng.standard_normal(x.getLocalSize()))
    dx.setArray(0.002 * rng.standard_normal(dx.getLocalSize()))
    moved.waxpy(1.0, x, dx)
    local = np.max(np.abs(_local_stretches(model, moved) - _local_stretches(model, x)))
    change = MPI.COMM_WORLD.allreduce(local, op=MPI.MAX)
    assert change > 1e-3  # a change to be measured
    assert model.stretch_limited_fraction(x, dx, 0.5 * change) == pytest.approx(0.5, rel=1e-12)
    assert model.stretch_limited_fraction(x, dx, 1.01 * change) == 1.0
    calls = []
    model.trusses.largest_stretch_change = lambda *a: calls.append(a) or np.inf
    dx.scale(1e-6)  # 2 sqrt(3) ||dx||_inf / L_min far below the limit
    assert model.stretch_limited_fraction(x, dx, 0.5 * change) == 1.0 and not calls
    for v in (x, dx, moved):
        v.destroy()


def test_a_model_without_trusses_takes_every_step_whole(small_model):
    model = small_model(n_meridian=8, kind="ecm-only")
    x = model.create_vector()
    x.set(0.1)
    assert model.stretch_limited_fraction(x, x, 1e-6) == 1.0
    x.destroy()


def test_the_default_limit_is_for_the_cycle_masses_only():
    assert DynamicRelaxationOptions(mass="multigrid").step_strain_limit == STRAIN_LIMIT
    assert DynamicRelaxationOptions(mass="two-grid").step_strain_limit == STRAIN_LIMIT
    assert DynamicRelaxationOptions(mass="block").step_strain_limit == 0.0
    assert DynamicRelaxationOptions(mass="cfl", strain_limit=0.1).step_strain_limit == 0.1


@pytest.mark.serial  # the iterates (and so which steps are shortened) depend on GAMG's partition
def test_the_strain_limit_alone_keeps_the_step_from_rest_stable(small_model, monkeypatch):
    """No step taken back: without the limit this step diverges (test_dr_take_back.py); with it
    the shortened steps converge to Newton's answer."""
    monkeypatch.setattr(dr_solver, "MAX_TAKE_BACKS", 0)
    reference = small_model(n_meridian=26, symmetry="quarter")
    with NewtonSolver(reference) as newton:
        ramp([30.0], reference.set_iop_mmHg, newton)
    model = small_model(n_meridian=26, symmetry="quarter")
    model.set_iop_mmHg(30.0)
    options = DynamicRelaxationOptions(mass="multigrid", rtol=1e-8)
    with RelaxationStepSolver(model, options, predictor=False) as solver:
        result = solver.solve_step()
    assert result.converged, result.reason
    assert result.extra["limited_steps"] >= 1 and result.extra["take_backs"] == 0
    np.testing.assert_allclose(model.apex_displacement_mm(), reference.apex_displacement_mm(), rtol=1e-6)


def _cone_first_level():
    """The keratoconus demo's first level from rest (half model, N_M = 26: on the coarser
    N_M = 16 of test_dr_damaged_region.py rule (a) does not stiffen this mass)."""
    model = CorneaModel(create(CorneaGeometry(), MeshParameters(26, 3, "half"), MPI.COMM_WORLD),
                        damage=CONE)
    model.set_iop_mmHg(1.5)
    with RelaxationStepSolver(model, DynamicRelaxationOptions(mass="multigrid", rtol=1e-10),
                              predictor=False) as solver:
        result = solver.solve_step()
    apex = model.apex_displacement_mm()
    model.close()
    return result, apex


@pytest.mark.serial
def test_a_settled_stiffening_gets_a_mass_of_the_state_reached(monkeypatch):
    """The cone's first level from rest: rule (a) stiffens the first mass in the transient; a
    new mass once ||R|| has fallen SETTLED-fold converges in fewer iterations than the heavier
    mass kept, to the same answer."""
    renewed, apex = _cone_first_level()
    monkeypatch.setattr(step_length, "SETTLED", 0.0)  # ||R|| never falls below 0: mass kept
    kept, apex_kept = _cone_first_level()
    assert renewed.converged and kept.converged, (renewed.reason, kept.reason)
    assert renewed.extra["mass_assemblies"] > kept.extra["mass_assemblies"]
    assert renewed.iterations < 0.85 * kept.iterations, (renewed.iterations, kept.iterations)
    assert apex == pytest.approx(apex_kept, rel=1e-7)
