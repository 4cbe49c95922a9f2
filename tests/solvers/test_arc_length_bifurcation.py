"""A bifurcation on the path (an eigenvalue of the tangent crossing zero with no load
extremum) is detected and bracketed by bisection to the closed form: the braced column of
`_column.py`, which buckles sideways at p_cr = k L / (2 + k L/(EA))."""

import pytest
from mpi4py import MPI

from _column import BracedColumn
from cornea_fenicsx.solvers.arc_length import ArcLengthOptions, ArcLengthSolver


def test_the_column_bifurcates_at_its_critical_load():
    model = BracedColumn(MPI.COMM_WORLD)
    p_cr = model.critical_load()
    opts = ArcLengthOptions(target_load=8.0, initial_arc_length=0.1, max_arc_length=0.1, limit_tolerance=1e-9)
    with ArcLengthSolver(model, opts) as solver:
        out = solver.trace()
    assert out.converged and out.reason == "target_load reached" and out.limit_points == []
    assert len(out.bifurcation_points) == 1
    point = out.bifurcation_points[0]
    lo, hi = point.load_bracket
    assert lo < p_cr < hi or abs(point.load_parameter - p_cr) <= 1e-8 * p_cr
    assert point.load_parameter == pytest.approx(p_cr, rel=1e-8) and point.refined
    assert point.pivots == (0, 1)
    for step in out.steps:  # stable below p_cr, not above; the load rises all along
        assert step.stable == (step.load_parameter < p_cr)
        assert step.load_direction == 1
    flagged = [s for s in out.steps if s.bifurcation]
    assert len(flagged) == 1 and flagged[0].bifurcation_point is point
