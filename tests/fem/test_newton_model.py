"""The coupled model with Newton: follower load, quadratic convergence, symmetry, MPI."""

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp


def _field(X, amplitude):
    """A smooth displacement field of the reference coordinates (the same on any partition)."""
    return amplitude * np.stack([np.sin(X[:, 1]) * X[:, 2], np.cos(X[:, 0]) * X[:, 1], X[:, 0] * X[:, 1] / 5], 1)


def _smooth_field(model, amplitude):
    X = model.cmesh.grid.nodes[model.dofmap.node_of_dof]
    model.u.x.array[:] = _field(X, amplitude).ravel()


def test_follower_pressure_equals_p_times_deformed_area_vector(small_model):
    import dolfinx.fem.petsc as fp
    from petsc4py import PETSc

    model = small_model(n_meridian=8)
    _smooth_field(model, 0.05)
    model.set_iop_mmHg(30)
    b = fp.assemble_vector(model.forms.pressure_load)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    n_owned = model.V.dofmap.index_map.size_local
    total = model.cmesh.comm.allreduce(b.array.reshape(-1, 3)[:n_owned].sum(axis=0))
    # numpy: the deformed vector area of each bilinear posterior quad is (x2 - x0) x (x3 - x1) / 2
    grid = model.cmesh.grid
    X = grid.nodes
    x = (X + _field(X, 0.05))[grid.facets["posterior"]]
    area = 0.5 * np.cross(x[:, 2] - x[:, 0], x[:, 3] - x[:, 1]).sum(axis=0)
    p = 30 * 1.33322e-4
    # internal-minus-external sign: the residual holds +p * (outward area vector); the posterior
    # outward normal points backwards (-z), so the IOP pushes the cornea forwards
    np.testing.assert_allclose(total, -p * area if area[2] > 0 else p * area, rtol=1e-10, atol=1e-14)
    assert total[2] < 0


def test_newton_converges_quadratically(small_model):
    from cornea_fenicsx.solvers.newton_options import NewtonOptions

    model = small_model(n_meridian=8)
    with NewtonSolver(model, NewtonOptions(jacobian_reuse=0.0)) as solver:  # Newton's method proper
        model.set_iop_mmHg(15)
        res = solver.solve_step()
    assert res.converged
    r = np.array(res.residual_norms)
    r = r[r > 1e-13]  # above round-off
    orders = np.log(r[2:] / r[1:-1]) / np.log(r[1:-1] / r[:-2])
    assert orders[-1] > 1.7, f"residuals {r}"


def _apex_curve(model, levels=(5.0, 10.0, 15.0)):
    out = []
    with NewtonSolver(model) as solver:
        ramp(levels, model.set_iop_mmHg, solver, on_level=lambda rec: out.append(model.apex_displacement_mm()))
    return np.array(out)


def test_quarter_model_gives_the_full_answer_and_parallel_equals_serial(small_model):
    full = _apex_curve(small_model(n_meridian=8, symmetry="full"))
    quarter = _apex_curve(small_model(n_meridian=8, symmetry="quarter"))
    np.testing.assert_allclose(quarter, full, rtol=1e-8)
    assert np.all(np.diff(full) > 0) and full[0] > 0
    serial = _apex_curve(small_model(n_meridian=8, symmetry="full", comm=MPI.COMM_SELF))
    np.testing.assert_allclose(full, serial, rtol=1e-8)


def test_pinned_limbus_is_more_compliant_than_clamped(small_model):
    clamped = _apex_curve(small_model(n_meridian=8, symmetry="quarter"), levels=(15.0,))
    pinned = _apex_curve(small_model(n_meridian=8, symmetry="quarter", limbus="pinned"), levels=(15.0,))
    assert pinned[0] > clamped[0] * 1.01


def test_failed_step_restores_the_last_converged_state(small_model):
    model = small_model(n_meridian=6, symmetry="quarter")
    with NewtonSolver(model) as solver:
        model.set_iop_mmHg(5)
        assert solver.solve_step().converged
        before = model.u.x.array.copy()
        model.set_iop_mmHg(1e6)  # far beyond what the cornea bears
        res = solver.solve_step()
        assert not res.converged and res.reason
        np.testing.assert_array_equal(model.u.x.array, before)


def test_gmres_gamg_gives_the_lu_answer(small_model):
    from cornea_fenicsx.solvers.newton_options import NewtonOptions

    model = small_model(n_meridian=8, symmetry="quarter")
    lu = _apex_curve(model, levels=(10.0,))
    model = small_model(n_meridian=8, symmetry="quarter")
    with NewtonSolver(model, NewtonOptions(linear_solver="gmres-gamg")) as solver:
        ramp([10.0], model.set_iop_mmHg, solver)  # cut-backs allowed: GAMG is weaker far from the solution
        assert solver.snes.getKSP().getType() == "gmres" and solver.snes.getKSP().getPC().getType() == "gamg"
        np.testing.assert_allclose(model.apex_displacement_mm(), lu[0], rtol=1e-8)


def test_lagged_jacobian_gives_the_newton_answer_with_fewer_factorisations(small_model):
    """solver.newton.jacobian_lag = 2: the same apex; more iterations, fewer Jacobians."""
    from cornea_fenicsx.solvers.newton_options import NewtonOptions

    counts, apex = {}, {}
    for lag in (1, 2):
        model = small_model(n_meridian=8, symmetry="quarter")
        calls = [0]
        jacobian = model.jacobian

        def counting(x, J, jacobian=jacobian, calls=calls):
            calls[0] += 1
            jacobian(x, J)

        model.jacobian = counting
        iterations = []
        with NewtonSolver(model, NewtonOptions(jacobian_lag=lag, jacobian_reuse=0.0)) as solver:
            ramp([5.0, 10.0, 15.0], model.set_iop_mmHg, solver,
                 on_level=lambda rec: iterations.append(rec.iterations))
        counts[lag], apex[lag] = (calls[0], sum(iterations)), model.apex_displacement_mm()
    np.testing.assert_allclose(apex[2], apex[1], rtol=1e-9)
    assert counts[2][0] < counts[1][0] and counts[2][1] >= counts[1][1]


def test_jacobian_is_reused_exactly_where_the_last_iteration_contracted_enough(small_model):
    """jacobian_reuse = θ: a step evaluates J at its first iteration and wherever the last
    iteration cut ||R|| by less than θ, else keeps the last one (a chord step); it reaches the
    state Newton's method does, with fewer Jacobians."""
    from cornea_fenicsx.solvers.newton_options import NewtonOptions

    theta, levels = 0.1, [5.0, 10.0, 15.0]
    apex, evaluated = {}, {}
    for reuse in (0.0, theta):
        model = small_model(n_meridian=8, symmetry="quarter")
        solver = NewtonSolver(model, NewtonOptions(jacobian_reuse=reuse))
        jacobian, at = model.jacobian, []  # the iteration of the step at each evaluation
        model.jacobian = lambda x, J: (at.append(len(solver._history) - 1), jacobian(x, J))
        steps = []
        with solver:
            for target in levels:
                model.set_iop_mmHg(target)
                start = len(at)
                steps.append((solver.solve_step(), at[start:]))
        assert all(res.converged and res.extra["jacobians"] == len(calls) for res, calls in steps)
        for res, calls in steps:
            r = res.residual_norms
            expected = [k for k in range(len(r) - 1) if k == 0 or r[k] > reuse * r[k - 1]]
            assert calls == expected, f"residuals {r}"
        apex[reuse], evaluated[reuse] = model.apex_displacement_mm(), sum(len(c) for _, c in steps)
    np.testing.assert_allclose(apex[theta], apex[0.0], rtol=1e-9)
    assert evaluated[theta] < evaluated[0.0]
