"""Arc-length continuation on the cornea without collagen (benchmarks/stability.py's
"no-collagen" variant: materials.collagen.k1_MPa = 0): the crosslinks carry the load alone,
pass their force peak, and the cornea has a limit load that load control cannot pass.

Measured (quarter model, N_M = 6, N_L = 3, clamped; serial and mpirun -n 2 alike): the limit
at 32.892 mmHg between steps 7 and 8, apex 0.432 mm; Newton's load stepping reaches
32.892 mmHg and fails towards 35 mmHg."""

import pytest

from cornea_fenicsx.constitutive.collagen import Collagen
from cornea_fenicsx.constitutive.materials import Materials
from cornea_fenicsx.fem.parameters import MMHG_TO_MPA
from cornea_fenicsx.solvers.arc_length import ArcLengthOptions, ArcLengthSolver
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import LoadSteppingFailure, ramp

NO_COLLAGEN = Materials(collagen=Collagen(k1_MPa=0.0))


def _model(small_model):
    return small_model(n_meridian=6, symmetry="quarter", materials=NO_COLLAGEN)


def test_the_limit_load_of_the_cornea_without_collagen(small_model):
    model = _model(small_model)
    opts = ArcLengthOptions(target_load=40 * MMHG_TO_MPA, initial_arc_length=0.1, max_steps=9,
                            limit_tolerance=1e-6)
    with ArcLengthSolver(model, opts, metric=lambda x: model.apex_displacement_mm()) as solver:
        out = solver.trace()
    assert out.converged and out.reason == "max_steps reached"
    assert len(out.limit_points) == 1
    limit = out.limit_points[0]
    assert limit.kind == "maximum" and limit.refined
    before, at = out.steps[limit.step - 2], out.steps[limit.step - 1]
    # the LDLᵀ count flips from 0 to >= 1 across the limit point; stable before it, not after
    assert all(s.negative_pivots == 0 and s.stable for s in out.steps[: limit.step - 1])
    assert before.negative_pivots == 0 and at.negative_pivots >= 1 and at.is_limit
    assert all(s.load_direction == -1 and not s.stable for s in out.steps[limit.step - 1:])
    assert out.steps[-1].load_parameter < limit.load_parameter
    assert limit.load_parameter / MMHG_TO_MPA == pytest.approx(32.892, abs=0.01)
    assert before.metric < limit.metric < at.metric

    # load control gets to the limit load (from below) and no further
    newton_model = _model(small_model)
    with NewtonSolver(newton_model) as newton:
        with pytest.raises(LoadSteppingFailure) as failure:
            ramp([10.0, 20.0, 30.0, 35.0], newton_model.set_iop_mmHg, newton)
    reached = failure.value.iop_reached * MMHG_TO_MPA
    assert reached <= limit.load_parameter * (1 + 1e-6) and reached >= 0.999 * limit.load_parameter


@pytest.mark.serial  # a dense eigenvalue solve of the assembled tangent
def test_the_tangent_is_singular_at_the_limit_point(small_model):
    """At the refined limit load the tangent's lowest eigenvalue (its symmetric part's,
    Dirichlet rows excluded) has fallen to ~0 from its value at the unloaded cornea."""
    import numpy as np

    model = _model(small_model)
    dofs = np.setdiff1d(np.arange(model.state.getSize()), model.bc_dofs)

    def lowest_eigenvalue():
        J = model.create_matrix()
        model.jacobian(model.state, J)
        K = J.convert("dense").getDenseArray()[np.ix_(dofs, dofs)]
        J.destroy()
        return np.min(np.abs(np.linalg.eigvalsh(0.5 * (K + K.T))))

    unloaded = lowest_eigenvalue()
    opts = ArcLengthOptions(target_load=40 * MMHG_TO_MPA, initial_arc_length=0.1, max_steps=9,
                            limit_tolerance=1e-9)
    with ArcLengthSolver(model, opts, metric=lambda x: model.apex_displacement_mm()) as solver:
        solver.trace()
        (load, state), = solver.limit_states
        model.set_load_parameter(load)
        model.set_state(state)
        at_limit = lowest_eigenvalue()
    print(f"lowest eigenvalue: unloaded {unloaded:.4g}, at the limit {at_limit:.4g}")
    assert at_limit < 1e-4 * unloaded  # measured: 8e-9 against 1.1e-3
