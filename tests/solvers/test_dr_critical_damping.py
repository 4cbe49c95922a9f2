"""The discrete critical damping of DR's central-difference recurrence (critical_damping.py)."""

import numpy as np
import pytest
from petsc4py import PETSc

from cornea_fenicsx.solvers.dynamic_relaxation import solver as dr_solver
from cornea_fenicsx.solvers.dynamic_relaxation.critical_damping import critical_damping, steady, viscous_damping
from cornea_fenicsx.solvers.dynamic_relaxation.options import DynamicRelaxationOptions

from test_dynamic_relaxation import fixed_fixed_chain, gather


def mode_roots(omega_dt, cdt, beta):
    """The roots z of one mode's recurrence u^{n+1} = (1 + a − (1+β)μ') u^n − (a − βμ') u^{n−1}:
    written from the solver's update, v^{n+½} = a v^{n−½} − b (f^n), f = λ(u^n + β(u^n − u^{n−1})),
    u^{n+1} = u^n + Δt v^{n+½}, so that a wrong derivation in the module shows up here."""
    lam_dt2 = omega_dt**2
    a, b_dt = (2 - cdt) / (2 + cdt), 2 / (2 + cdt)  # b Δt = 2Δt²/(2 + cΔt), in units of Δt²
    # state (u^n, u^{n−1}) -> (u^{n+1}, u^n)
    step = np.array([[1 + a - b_dt * lam_dt2 * (1 + beta), -(a - b_dt * lam_dt2 * beta)], [1.0, 0.0]])
    return np.linalg.eigvals(step)


@pytest.mark.parametrize("beta", [0.0, 0.25])
@pytest.mark.parametrize("omega_dt", [0.05, 0.2, 0.457, 0.8, 1.2])
def test_critical_damping_is_the_double_root_and_the_fastest_decay(omega_dt, beta):
    x = critical_damping(omega_dt, beta)
    z = mode_roots(omega_dt, x, beta)
    assert abs(z[0] - z[1]) < 1e-6 ** 0.5  # a double root (it splits like √ of an error)
    scan = np.linspace(0.0, 1.999, 4001)
    radius = np.array([max(abs(mode_roots(omega_dt, c, beta))) for c in scan])
    assert max(abs(z)) <= radius.min() + 1e-6  # no damping in [0, 2) decays the mode faster
    assert abs(scan[radius.argmin()] - x) < 2e-3
    two_omega = max(abs(mode_roots(omega_dt, min(2 * omega_dt, 1.999), beta)))
    if omega_dt >= 0.2:  # c = 2ω over-damps it, visibly once ωΔt is not small
        assert two_omega > max(abs(z)) + 0.01


def test_critical_damping_closed_form_and_limits():
    w = np.array([0.01, 0.3, 1.0, 1.9])
    assert np.allclose([critical_damping(x) for x in w], w * np.sqrt(4 - w**2), rtol=1e-12)
    assert critical_damping(1e-4) == pytest.approx(2e-4, rel=1e-8)  # c -> 2ω as ωΔt -> 0
    assert critical_damping(2.1) is None  # beyond the stability limit ω²Δt² = 4
    assert viscous_damping(2.1, 0.0, in_tail=True) == pytest.approx(4.2)  # then c = 2ω
    assert viscous_damping(0.457, 0.0, in_tail=False) == pytest.approx(0.914)  # the transient
    assert viscous_damping(0.457, 0.0, in_tail=True) == pytest.approx(0.457 * np.sqrt(4 - 0.457**2))


def test_steady_frequency():
    """The tail's test: the last 4 Rayleigh ω₀ within 2 % (the keratoconus tails: 0.457-0.462)."""
    assert steady([1.7, 0.9, 0.457, 0.459, 0.462, 0.461])
    assert not steady([1.586, 0.678, 0.583, 0.502, 0.471, 0.461])  # a transient
    assert not steady([0.46, 0.46, 0.46])  # too few
    assert not steady([0.0, 0.0, 0.0, 0.0])
    assert not steady([0.46, 0.46, 0.46, 0.50])


def test_discrete_critical_damping_shortens_the_v_cycle_tail(monkeypatch):
    """The chain (n = 400) by DR with the V-cycle mass and every default converges to K⁻¹F in
    fewer iterations with the discrete critical damping in the tail than with c = 2ω₀ there
    (measured: 28 against 38 serially, 28 against 37 on 2 ranks); the paper's Gershgorin mass
    is untouched by it (its iterates are c = 2ω₀'s to the last bit)."""
    comm, tail_of_solve = PETSc.COMM_WORLD, dr_solver.DAMPING_TAIL
    counts, answers = {}, {}
    for tail in (tail_of_solve, 0.0):
        monkeypatch.setattr(dr_solver, "DAMPING_TAIL", tail)
        for mass in ("multigrid", "gershgorin"):
            chain = fixed_fixed_chain(comm, n=400 if mass == "multigrid" else 40)
            dr = chain.solver(DynamicRelaxationOptions(rtol=1e-10, mass=mass))
            u = chain.vec()
            res = dr.solve(u, chain.F.norm())
            dr.close()
            assert res.converged, (tail, mass, res.reason)
            u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(chain.n)), chain.load)
            assert np.linalg.norm(gather(u) - u_ref) < 1e-8 * np.linalg.norm(u_ref)
            counts[tail, mass], answers[tail, mass] = res.iterations, gather(u)
    assert counts[tail_of_solve, "multigrid"] <= 0.85 * counts[0.0, "multigrid"], counts
    assert counts[tail_of_solve, "gershgorin"] == counts[0.0, "gershgorin"]
    assert np.array_equal(answers[tail_of_solve, "gershgorin"], answers[0.0, "gershgorin"])
