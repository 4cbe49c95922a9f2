"""Arc-length continuation on the shallow von Mises truss with a soft spring in series
(`_von_mises.py`): the load rises to a maximum, falls through zero to a minimum and rises again
once the arch has snapped through (w > 2h), while the loaded top node's displacement snaps back.
The exact path, its limit points and its stability are closed-form."""

import math

import numpy as np
import pytest

from _von_mises import APEX_Y, VonMisesTruss, gather
from cornea_fenicsx.solvers import petsc_options
from cornea_fenicsx.solvers.arc_length import ArcLengthOptions, ArcLengthSolver
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.newton_options import NewtonOptions
from cornea_fenicsx.solvers.stepping import ramp

TARGET = 0.5  # N: above the first limit load (0.381 N), reached at w ≈ 2.19 mm > 2h
TIGHT = dict(rtol=1e-12, atol=1e-14, limit_tolerance=1e-10)


def _apex_w(model):
    return lambda x: model.w_v(x)[0]


def _trace(model, **options):
    """(trace, per-step arrays w, v, p) of a full trace from the unloaded state."""
    rows = []
    with ArcLengthSolver(model, ArcLengthOptions(**{"target_load": TARGET, **TIGHT, **options}),
                         metric=_apex_w(model)) as solver:
        out = solver.trace(on_step=lambda s: rows.append((*model.w_v(), s.load_parameter)))
    w, v, p = np.array(rows).T
    return out, w, v, p


@pytest.fixture(scope="module", params=[1.0, 0.0], ids=["spherical", "cylindrical"])
def traced(request, comm_world):
    model = VonMisesTruss(comm_world)
    return (model, *_trace(model, psi=request.param))


@pytest.fixture(scope="module")
def comm_world():
    from mpi4py import MPI
    return MPI.COMM_WORLD


def test_the_path_is_the_exact_one_through_both_limit_points(traced):
    model, out, w, v, p = traced
    p_max = model.exact_load(model.exact_limits()[0])
    assert out.converged and out.reason == "target_load reached"
    assert out.steps[-1].on_target and out.steps[-1].load_parameter == TARGET
    np.testing.assert_array_less(np.abs(p - model.exact_load(w)), 1e-6 * p_max)
    np.testing.assert_array_less(np.abs(v - (w + p / model.k)), 1e-6 * np.max(v))
    # the path went up, down (through p = 0 to the minimum), up again, beyond w = 2h
    w1, w2 = model.exact_limits()
    assert np.all(np.diff(w) > 0) and w[-1] > 2 * model.h
    assert np.any((w > w1) & (w < w2) & (p < 0)) and np.any(w > w2)
    assert np.any(np.diff(v) < 0), "the top node's displacement snaps back"


def test_the_limit_loads_are_the_exact_extrema(traced):
    model, out, *_ = traced
    w_exact = model.exact_limits()
    p_exact = model.exact_load(w_exact)
    assert [lp.kind for lp in out.limit_points] == ["maximum", "minimum"]
    found = np.array([lp.load_parameter for lp in out.limit_points])
    assert np.all(np.abs(found - p_exact) <= 1e-6 * np.abs(p_exact)), (found, p_exact)
    assert all(lp.refined and lp.load_error <= 1e-10 * abs(lp.load_parameter) for lp in out.limit_points)
    np.testing.assert_allclose([lp.metric for lp in out.limit_points], w_exact, rtol=1e-3)
    flagged = [s.step for s in out.steps if s.is_limit]
    assert flagged == [lp.step for lp in out.limit_points]


def test_unstable_exactly_between_the_limit_points(traced):
    model, out, w, _, _ = traced
    w1, w2 = model.exact_limits()
    stable = np.array([s.stable for s in out.steps])
    np.testing.assert_array_equal(stable, (w < w1) | (w > w2))
    pivots = np.array([s.negative_pivots for s in out.steps])
    np.testing.assert_array_equal(pivots, (model.exact_slope(w) < 0).astype(int))
    assert not any(s.bifurcation for s in out.steps)
    # dλ/ds's sign (the predictor's direction) is the sign of dp/dw: w grows along the path
    np.testing.assert_array_equal([s.load_direction for s in out.steps], np.sign(model.exact_slope(w)))


def test_a_point_on_the_stable_branch_is_newtons(comm_world):
    """Landed on target_load = 0.2 N (the stable rising branch), the arc-length point is the
    Newton solution at that load (load stepped from 0)."""
    arc_model, newton_model = VonMisesTruss(comm_world), VonMisesTruss(comm_world)
    with ArcLengthSolver(arc_model, ArcLengthOptions(target_load=0.2, **TIGHT)) as solver:
        out = solver.trace()
    assert out.reason == "target_load reached" and out.steps[-1].load_parameter == 0.2
    with NewtonSolver(newton_model, NewtonOptions(rtol=1e-12, atol=1e-14, line_search="basic")) as newton:
        ramp([0.05, 0.1, 0.15, 0.2], newton_model.set_load_parameter, newton)
    ua, un = gather(arc_model.state), gather(newton_model.state)
    assert np.max(np.abs(ua - un)) <= 1e-10 * np.max(np.abs(un))
    assert abs(arc_model.exact_load(-ua[APEX_Y]) - 0.2) <= 1e-10


def test_a_restart_from_the_saved_direction_continues_the_same_path(comm_world):
    """Interrupted after 9 steps (past the first limit point), a new solver started from the
    model's state and load with the old increment, arc length and scale retraces the rest."""
    full = [s.load_parameter for s in _trace(VonMisesTruss(comm_world))[0].steps]
    model = VonMisesTruss(comm_world)
    opts = ArcLengthOptions(target_load=TARGET, **TIGHT)
    with ArcLengthSolver(model, ArcLengthOptions(target_load=TARGET, max_steps=9, **TIGHT)) as first:
        head = first.trace()
        assert head.reason == "max_steps reached" and len(head.limit_points) == 1
        saved = dict(increment=first.increment.copy(), load_increment=first.load_increment,
                     arc_length=first.arc_length, displacement_scale=first.displacement_scale,
                     force_scale=first.force_scale, step=first.step)
    with ArcLengthSolver(model, opts) as second:
        second.start(**saved)
        saved["increment"].destroy()
        tail = second.trace()
    assert [s.step for s in tail.steps] == list(range(10, len(full) + 1))
    np.testing.assert_allclose([s.load_parameter for s in head.steps + tail.steps], full, rtol=0, atol=1e-12)
    assert len(tail.limit_points) == 1 and tail.limit_points[0].kind == "minimum"


def test_step_by_step_and_the_other_end_conditions(comm_world):
    model = VonMisesTruss(comm_world)
    opts = ArcLengthOptions(target_load=TARGET, max_displacement=1.0, stability="none")
    with ArcLengthSolver(model, opts, metric=_apex_w(model)) as solver:
        solver.start()
        steps = []
        while not solver.finished:
            steps.append(solver.advance())
            assert steps[-1].metric == pytest.approx(model.w_v()[0], abs=1e-15)
            assert solver.model.load_parameter == steps[-1].load_parameter
        with pytest.raises(RuntimeError, match="the trace has ended"):
            solver.advance()
    assert solver.reason == "max_displacement reached"
    assert steps[-1].metric >= 1.0 > steps[-2].metric
    assert all(s.negative_pivots is None and s.stable is None for s in steps)
    assert [s.is_limit for s in steps].count(True) == 1  # detected without the inertia


def test_a_tangent_that_is_not_symmetric_gets_lu_and_no_stability(comm_world):
    model = VonMisesTruss(comm_world)
    model.tangent_is_symmetric = False
    with ArcLengthSolver(model, ArcLengthOptions(target_load=TARGET, **TIGHT)) as solver:
        assert solver.system.ksp.getPC().getType() == "lu"
        out = solver.trace()
    assert out.converged and len(out.limit_points) == 2
    assert all(s.stable is None and s.negative_pivots is None for s in out.steps)


def test_the_direct_solver_and_its_options(comm_world):
    model = VonMisesTruss(comm_world)
    with ArcLengthSolver(model, ArcLengthOptions(target_load=TARGET, max_steps=2)) as solver:
        solver.trace()
        pc = solver.system.ksp.getPC()
        assert pc.getType() == "cholesky" and pc.getFactorSolverType() == "mumps"
        F = pc.getFactorMatrix()
        assert F.getMumpsIcntl(7) == 5 and F.getMumpsIcntl(13) == 1
        prefix = solver.system.prefix
        assert prefix.startswith("cornea_arclength_") and petsc_options.present(prefix) == []
        assert solver.system.negative_pivots() == 0
    assert solver.system is None  # closed: everything destroyed


def test_the_pivot_count_is_petscs_inertia(comm_world):
    """At an unstable point (between the limit points) MUMPS's INFOG(12) is PETSc's
    MatGetInertia (which needs the null-pivot detection ICNTL(24) = 1 as well, and in parallel
    ICNTL(13) = 1), on one rank or several."""
    model = VonMisesTruss(comm_world)
    opts = ArcLengthOptions(target_load=TARGET, max_steps=9, petsc_options={"mat_mumps_icntl_24": 1})
    with ArcLengthSolver(model, opts) as solver:
        out = solver.trace()
        assert out.steps[-1].negative_pivots == 1 and out.steps[-1].load_direction == -1
        # the solver's last factorisation is at that point
        negative, zero, positive = solver.system.ksp.getPC().getFactorMatrix().getInertia()
        assert (negative, zero, positive) == (1, 0, 11) == (solver.system.negative_pivots(), 0, 11)


class _Breaks(VonMisesTruss):
    """NaN residuals beyond w = 0.3 mm: no arc step can get there."""

    def residual(self, x, b):
        super().residual(x, b)
        if self.w_v(x)[0] > 0.3:
            b.set(math.nan)


def test_a_failed_step_keeps_the_last_converged_point(comm_world):
    model = _Breaks(comm_world)
    opts = ArcLengthOptions(target_load=TARGET, min_arc_length=1e-3)
    with ArcLengthSolver(model, opts, metric=_apex_w(model)) as solver:
        out = solver.trace()
    last, failed = out.steps[-2], out.steps[-1]
    assert not out.converged and not failed.converged
    assert out.reason == failed.reason and "no convergence after" in out.reason and "not finite" in out.reason
    assert model.load_parameter == last.load_parameter == failed.load_parameter
    assert model.w_v()[0] == last.metric <= 0.3
    assert abs(model.exact_load(last.metric) - last.load_parameter) <= 1e-8
