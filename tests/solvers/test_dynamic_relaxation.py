"""Dynamic relaxation (MODEL.md §6) on spring systems distributed over PETSc.COMM_WORLD.

Every system is a set of springs between free dofs or the ground: with δ = D u (D the
springs × dofs incidence matrix, an MPIAIJ distributed by rows) the internal force is
T = Dᵀ f(δ), f = k δ (linear) or k (δ + δ³) (nonlinear), and the tangent Dᵀ diag(f′(δ)) D is
assembled spring by spring with off-process MatSetValues. The dense copies and numpy
eigen/Newton solves below are test-only references, computed redundantly on every rank.
"""

import math

import numpy as np
import pytest

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)
from petsc4py import PETSc

from _von_mises import gather  # the whole vector on every rank
from cornea_fenicsx.errors import InputError
from cornea_fenicsx.solvers.dynamic_relaxation.solver import DRResult, DynamicRelaxation
from cornea_fenicsx.solvers.dynamic_relaxation.options import DynamicRelaxationOptions


class Springs:
    """Springs (a, b) between dofs (−1 = ground), δ_s = u_b − u_a, on communicator `comm`."""

    def __init__(self, comm, n_dofs, springs, k, load, cubic=False):
        self.comm = comm
        self.n = n_dofs
        self.springs = np.asarray(springs, dtype=np.int64)
        self.k = np.asarray(k, dtype=float) * np.ones(len(self.springs))
        self.load = np.asarray(load, dtype=float)
        self.cubic = cubic
        ns = len(self.springs)

        self.F = PETSc.Vec().createMPI(n_dofs, comm=comm)
        lo, hi = self.F.getOwnershipRange()
        self.F.setArray(self.load[lo:hi])
        self.F.assemble()

        self.D = PETSc.Mat().createAIJ(((PETSc.DECIDE, ns), (hi - lo, n_dofs)), nnz=(2, 2), comm=comm)
        self.D.setUp()
        rlo, rhi = self.D.getOwnershipRange()
        self.srange = (rlo, rhi)
        for s in range(rlo, rhi):
            a, b = self.springs[s]
            if b >= 0:
                self.D.setValue(s, b, 1.0)
            if a >= 0:
                self.D.setValue(s, a, -1.0)
        self.D.assemble()
        self.delta = self.D.createVecLeft()
        self.fs = self.D.createVecLeft()

        self.K = PETSc.Mat().createAIJ(((hi - lo, n_dofs), (hi - lo, n_dofs)), nnz=(3, 2), comm=comm)
        self.K.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        self.K.setUp()
        self.K.assemble()

    def vec(self, values=None):
        x = self.F.duplicate()
        if values is None:
            x.set(0.0)
        else:
            lo, hi = x.getOwnershipRange()
            x.setArray(np.asarray(values, dtype=float)[lo:hi])
        return x

    def _k_local(self):
        return self.k[self.srange[0]:self.srange[1]]

    def residual(self, u, r):
        self.D.mult(u, self.delta)
        d = self.delta.getArray(readonly=True)
        f = self._k_local() * (d + d**3 if self.cubic else d)
        self.fs.setArray(f)
        self.D.multTranspose(self.fs, r)
        r.axpy(-1.0, self.F)

    def tangent(self, u, K):
        self.D.mult(u, self.delta)
        d = self.delta.getArray(readonly=True)
        w = self._k_local() * (1.0 + 3.0 * d**2 if self.cubic else np.ones_like(d))
        for i, s in enumerate(range(*self.srange)):
            a, b = self.springs[s]
            idx = [j for j in (a, b) if j >= 0]
            sg = np.array([(-1.0 if j == a else 1.0) for j in idx])
            K.setValues(idx, idx, w[i] * np.outer(sg, sg), addv=PETSc.InsertMode.ADD_VALUES)

    # -- dense references (test only) ----------------------------------------------------
    def dense_incidence(self):
        D = np.zeros((len(self.springs), self.n))
        for s, (a, b) in enumerate(self.springs):
            if b >= 0:
                D[s, b] += 1.0
            if a >= 0:
                D[s, a] -= 1.0
        return D

    def dense_tangent(self, u):
        D = self.dense_incidence()
        d = D @ u
        w = self.k * (1.0 + 3.0 * d**2 if self.cubic else np.ones_like(d))
        return D.T @ (w[:, None] * D)

    def dense_residual(self, u):
        D = self.dense_incidence()
        d = D @ u
        return D.T @ (self.k * (d + d**3 if self.cubic else d)) - self.load

    def newton(self, tol=1e-14):
        u = np.zeros(self.n)
        for _ in range(100):
            du = np.linalg.solve(self.dense_tangent(u), -self.dense_residual(u))
            u += du
            if np.linalg.norm(du) <= tol * np.linalg.norm(u):
                break
        return u

    def solver(self, options, **kw):
        return DynamicRelaxation(self.residual, self.tangent, options, self.comm,
                                 tangent_matrix=self.K, **kw)


def fixed_fixed_chain(comm, n=50, k=1.0, f=1.0, cubic=False):
    """n free nodes between two grounded ends, n + 1 springs, uniform load f per node."""
    springs = [(-1, 0)] + [(i, i + 1) for i in range(n - 1)] + [(n - 1, -1)]
    return Springs(comm, n, springs, k, np.full(n, f), cubic=cubic)


def critically_damped_iterations(h, alpha, rtol):
    """Predicted DR iterations for a mode of frequency ω (h = ωΔt) critically damped, c = 2ω.

    For one M-orthonormal mode x (u − u* = x φ, R = −λ x Mφ, λ = ω²) the DR recurrence is
        x^{n+1} − x^n = a (x^n − x^{n−1}) − b λ x^n,  a = (2 − cΔt)/(2 + cΔt), b = 2Δt²/(2 + cΔt),
    i.e. z² − (1 + a − bλ) z + a = 0. With cΔt = 2h this has the exact roots
        z₁ = 1/(1 + h),  z₂ = 1 − h
    (substitute: 1 + a − bλ = (2 − h²)/(1 + h), a = (1 − h)/(1 + h)), a nearly double root.
    The start v^{½} = (Δt/2) M⁻¹R⁰ gives x¹ = (1 − h²/2) x⁰, hence
        x^n / x⁰ = A z₁ⁿ + (1 − A) z₂ⁿ,  A = (1 − h/2)(1 + h)/h,
    which for n h² ≪ 1 is the continuous critically damped response (1 + ωt) e^{−ωt},
    t = nΔt (z₁ⁿ − z₂ⁿ ≈ n h² e^{−nh}). The residual of the mode is ∝ x, so it is not the bare
    exponential: the (1 + ωt) factor costs ln(1 + ωt) ≈ 3 extra units of ωt at 1e-8, i.e.
    ωt ≈ 21.4 instead of ln(1e8) = 18.4 (+16 %).

    Late in the iteration the residual is the lowest mode's (every faster mode, underdamped by
    c = 2ω₁, decays with the same envelope e^{−ω₁t} but without the (1 + ω₁t) factor, and the
    uniform load puts ~90 % of ‖F‖ in mode 1), so the solve stops at the first n with
        α · |x^n / x⁰| ≤ rtol,   α = ‖(mode-1 part of F)‖₂ / ‖F‖₂.
    """
    A = (1 - h / 2) * (1 + h) / h
    z1, z2 = 1 / (1 + h), 1 - h
    n = 0
    while alpha * abs(A * z1**n + (1 - A) * z2**n) > rtol:
        n += 1
    return n


def lowest_mode(chain, options):
    """ω₁ of M⁻¹K with the Gershgorin mass, and α = mode-1 share of ‖F‖₂ (dense, test only)."""
    K = chain.dense_tangent(np.zeros(chain.n))
    m = options.stability_factor * options.time_step**2 / 4 * np.abs(K).sum(axis=1)
    s = 1 / np.sqrt(m)
    lam, psi = np.linalg.eigh(s[:, None] * K * s[None, :])
    phi1 = s * psi[:, 0]  # M-orthonormal
    beta1 = phi1 @ chain.load
    alpha = abs(beta1) * np.linalg.norm(m * phi1) / np.linalg.norm(chain.load)
    return math.sqrt(lam[0]), alpha, m


def test_options_validation():
    with pytest.raises(InputError) as e:
        DynamicRelaxationOptions(mass="lumped")
    assert e.value.field == "mass"
    with pytest.raises(InputError) as e:
        DynamicRelaxationOptions(damping="viscous")
    assert e.value.field == "damping"
    for bad in ("sometimes", "every:0", "every:x", "every:"):
        with pytest.raises(InputError) as e:
            DynamicRelaxationOptions(mass_refresh=bad)
        assert e.value.field == "mass_refresh"
    assert DynamicRelaxationOptions(mass_refresh="every:25").refresh_interval == 25
    for name, bad in (("time_step", 0.0), ("time_step", float("nan")), ("rtol", -1.0),
                      ("max_iterations", 0), ("max_iterations", 2.5), ("safety", 0.9),
                      ("damping_limit", 2.0), ("refresh_growth", 1.0), ("divergence_factor", 1.0)):
        with pytest.raises(InputError) as e:
            DynamicRelaxationOptions(**{name: bad})
        assert e.value.field == name
    with pytest.raises(InputError):
        DynamicRelaxationOptions(rtol=0.0, atol=0.0)
    for bad in (-0.1, 1.5, float("nan"), "0.2"):
        with pytest.raises(InputError) as e:
            DynamicRelaxationOptions(stiffness_damping=bad)
        assert e.value.field == "stiffness_damping"
    with pytest.raises(InputError) as e:
        DynamicRelaxationOptions(mass="cfl", stiffness_damping=0.25)
    assert e.value.field == "stiffness_damping" and "cfl" in str(e.value)


def test_stiffness_damping_and_safety_defaults():
    """β: automatic for the V-cycle mass (0 until switched on, then 0.25), 0 for the others;
    safety 1.3 where β > 0, else 1.1; the masses are safety (1 + 2β) heavier than the bare
    bound; given values are kept."""
    plain, mg = DynamicRelaxationOptions(), DynamicRelaxationOptions(mass="multigrid")
    assert not plain.stiffness_damping_auto and plain.stiffness_damping_ratio == 0.0
    assert plain.stability_factor == plain.damped_stability_factor == 1.1
    assert mg.stiffness_damping_auto and mg.stiffness_damping_ratio == 0.25
    assert mg.stability_factor == 1.1 and mg.damped_stability_factor == pytest.approx(1.95)
    on = DynamicRelaxationOptions(mass="multigrid", stiffness_damping=0.25)
    assert not on.stiffness_damping_auto and on.stability_factor == pytest.approx(1.95)
    off = DynamicRelaxationOptions(mass="multigrid", stiffness_damping=0)
    assert (off.stiffness_damping_ratio, off.stability_factor) == (0.0, 1.1)
    given = DynamicRelaxationOptions(mass="block", stiffness_damping=0.5, safety=1.2)
    assert given.stability_factor == pytest.approx(2.4)


def test_rayleigh_damping_linear_chain():
    """ω₀ → ω₁ of M⁻¹K, iterations as critical damping predicts, result = K⁻¹F.

    rtol = 1e-10 because the displacement error is ≈ the relative residual here (the lowest
    mode carries both), and it must be below 1e-8.
    """
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm)
    opts = DynamicRelaxationOptions(rtol=1e-10)
    omega1, alpha, m = lowest_mode(chain, opts)
    predicted = critically_damped_iterations(omega1 * opts.time_step, alpha, opts.rtol)

    dr = chain.solver(opts)
    u = chain.vec()
    res = dr.solve(u, chain.F.norm())
    assert isinstance(res, DRResult)
    assert res.converged and res.reason == "converged", res.reason
    assert res.residual_norm <= opts.rtol * chain.F.norm()
    assert len(res.residual_history) == res.iterations + 1
    # The solver's mass is the Gershgorin mass.
    assert np.allclose(gather(dr.mass), m, rtol=1e-14)
    # The Rayleigh quotient tends to the first eigenfrequency.
    assert abs(res.omega / omega1 - 1) < 0.03, (res.omega, omega1)
    # Iterations as critical damping of the lowest mode predicts, ± 20 %.
    assert abs(res.iterations / predicted - 1) < 0.20, (res.iterations, predicted)
    # ... and the (1 + ωt) factor matters: the bare exponential e^{−ωt} predicts worse.
    bare = math.log(alpha / opts.rtol) / (omega1 * opts.time_step)
    assert abs(res.iterations - predicted) < abs(res.iterations - bare)
    # The converged displacement is the linear solution.
    u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(chain.n)), chain.load)
    err = np.linalg.norm(gather(u) - u_ref) / np.linalg.norm(u_ref)
    assert err < 1e-8, err


def test_time_step_does_not_matter():
    """With the Gershgorin mass (∝ Δt²) the iterates are independent of Δt."""
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=20)
    results = []
    for dt in (1.0, 0.01):
        u = chain.vec()
        res = chain.solver(DynamicRelaxationOptions(time_step=dt)).solve(u, chain.F.norm())
        assert res.converged
        results.append((res.iterations, gather(u)))
    assert abs(results[0][0] - results[1][0]) <= 1
    assert np.allclose(results[0][1], results[1][1], rtol=1e-7)


def test_nonlinear_springs_match_newton():
    """Stiffening springs k(δ + δ³), varying k, loads at several nodes: DR = Newton."""
    comm = PETSc.COMM_WORLD
    n = 12
    springs = [(-1, 0)] + [(i, i + 1) for i in range(n - 1)]
    k = np.linspace(1.0, 3.0, n)
    load = np.zeros(n)
    load[[3, 7, n - 1]] = [0.5, -0.3, 1.2]
    sys_ = Springs(comm, n, springs, k, load, cubic=True)
    u_newton = sys_.newton()
    assert np.abs(sys_.dense_incidence() @ u_newton).max() > 0.5  # really nonlinear
    opts = DynamicRelaxationOptions(rtol=1e-10)
    u = sys_.vec()
    res = sys_.solver(opts).solve(u, sys_.F.norm())
    assert res.converged, res.reason
    err = np.linalg.norm(gather(u) - u_newton) / np.linalg.norm(u_newton)
    assert err < 1e-8, err
    # The springs stiffen along the path (f′ up to ~3k): the mass must have been refreshed on
    # the way, and without refreshes the initial Gershgorin mass goes unstable.
    assert res.mass_assemblies > 1
    u = sys_.vec()
    never = sys_.solver(DynamicRelaxationOptions(rtol=1e-10, mass_refresh="never"))
    bad = never.solve(u, sys_.F.norm())
    assert not bad.converged and bad.reason.startswith("diverged")
    assert u.norm() == 0.0


def test_serial_equals_parallel():
    """The chain distributed over COMM_WORLD vs a copy on COMM_SELF: same iterations and u."""
    out = {}
    for name, comm in (("world", PETSc.COMM_WORLD), ("self", PETSc.COMM_SELF)):
        chain = fixed_fixed_chain(comm, n=37)
        u = chain.vec()
        res = chain.solver(DynamicRelaxationOptions(rtol=1e-9)).solve(u, chain.F.norm())
        assert res.converged
        out[name] = (res.iterations, gather(u))
    assert out["world"][0] == out["self"][0]
    assert np.allclose(out["world"][1], out["self"][1], rtol=1e-10, atol=0)
    if PETSc.COMM_WORLD.getSize() > 1:
        v = PETSc.Vec().createMPI(37, comm=PETSc.COMM_WORLD)
        assert v.getLocalSize() < 37  # really distributed


def test_kinetic_damping_linear_chain():
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=30)
    opts = DynamicRelaxationOptions(damping="kinetic", rtol=1e-8)
    u = chain.vec()
    res = chain.solver(opts).solve(u, chain.F.norm())
    assert res.converged, res.reason
    assert res.kinetic_resets > 0
    u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(chain.n)), chain.load)
    assert np.linalg.norm(gather(u) - u_ref) / np.linalg.norm(u_ref) < 1e-8


def test_too_small_cfl_mass_diverges_and_restores_u():
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=20)
    mass = chain.vec(np.full(chain.n, 1e-3))  # the right scale is ~4.4: far past the CFL limit
    opts = DynamicRelaxationOptions(mass="cfl", mass_refresh="never", max_iterations=10000)
    dr = DynamicRelaxation(chain.residual, None, opts, comm, cfl_mass=mass)
    u0 = np.linspace(0.0, 1.0, chain.n)
    u = chain.vec(u0)
    res = dr.solve(u, chain.F.norm())
    assert not res.converged
    assert res.reason.startswith("diverged"), res.reason
    assert res.iterations < 100
    assert np.array_equal(gather(u), u0)


def test_max_iterations_restores_u():
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=20)
    u = chain.vec()
    res = chain.solver(DynamicRelaxationOptions(max_iterations=5)).solve(u, chain.F.norm())
    assert not res.converged and res.reason == "max_iterations" and res.iterations == 5
    assert u.norm() == 0.0


def test_already_converged_and_monitor():
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=10)
    u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(chain.n)), chain.load)
    calls = []
    dr = chain.solver(DynamicRelaxationOptions(rtol=1e-6), monitor=lambda *a: calls.append(a))
    u = chain.vec(u_ref)
    res = dr.solve(u, chain.F.norm())
    assert res.converged and res.iterations == 0 and len(calls) == 1


def test_callback_exception_restores_u():
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=10)
    calls = [0]

    def residual(u, r):
        calls[0] += 1
        if calls[0] == 4:
            raise RuntimeError("assembly failed")
        chain.residual(u, r)

    dr = DynamicRelaxation(residual, chain.tangent, DynamicRelaxationOptions(), comm,
                           tangent_matrix=chain.K)
    u0 = np.linspace(0.0, 1.0, chain.n)
    u = chain.vec(u0)
    with pytest.raises(RuntimeError):
        dr.solve(u, chain.F.norm())
    assert np.array_equal(gather(u), u0)


@pytest.mark.parametrize("mass,bad", [("gershgorin", "nan"), ("block", "nan"), ("multigrid", "nan"),
                                      ("multigrid", "inf")])
def test_non_finite_tangent_fails_cleanly_and_restores_u(mass, bad):
    """A collapsed state (NaN or Inf in the tangent) ends the solve with a reason on every rank,
    not with numpy's LinAlgError from the block eigenvalues (a crash in the stability map) or a
    V-cycle built on NaN."""
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=10)

    def tangent(u, K):
        chain.tangent(u, K)
        K.assemble()
        if comm.rank == comm.size - 1:  # one rank's rows only: the check must be collective
            lo, _ = K.getOwnershipRange()
            K.setValue(lo, lo, float(bad), addv=PETSc.InsertMode.INSERT_VALUES)

    opts = DynamicRelaxationOptions(mass=mass, mass_scale="lanczos" if mass == "block" else "bound")
    dr = DynamicRelaxation(chain.residual, tangent, opts, comm, tangent_matrix=chain.K,
                           **({"mass_blocks": np.arange(*chain.F.getOwnershipRange()) // 2} if mass == "block" else {}))
    u0 = np.linspace(0.0, 1.0, chain.n)
    u = chain.vec(u0)
    result = dr.solve(u, chain.F.norm())
    assert not result.converged and result.reason.startswith("diverged: tangent is not finite")
    assert np.array_equal(gather(u), u0)


# -- block-diagonal mass ------------------------------------------------------------------------

def stiff_pairs(comm, pairs=15, k_soft=1.0, k_stiff=1000.0):
    """A chain of `pairs` stiff two-dof pairs joined by soft springs, grounded at both ends:
    the stiffness disparity a block mass (one block per pair) takes out."""
    n = 2 * pairs
    springs, k = [(-1, 0)], [k_soft]
    for i in range(pairs):
        springs.append((2 * i, 2 * i + 1))
        k.append(k_stiff)
        springs.append((2 * i + 1, 2 * i + 2 if i + 1 < pairs else -1))
        k.append(k_soft)
    return Springs(comm, n, springs, np.array(k), np.full(n, 1.0))


def pair_blocks(system):
    lo, hi = system.F.getOwnershipRange()
    return np.arange(lo, hi) // 2  # global ids: a pair split by the ownership stays one block


def dense_operator(mat, like):
    """A PETSc Mat as a dense array on every rank (test only), column by column."""
    n = like.getSize()
    out = np.zeros((n, n))
    e, y = like.duplicate(), like.duplicate()
    for j in range(n):
        e.set(0.0)
        if e.getOwnershipRange()[0] <= j < e.getOwnershipRange()[1]:
            e.setValue(j, 1.0)
        e.assemble()
        mat.mult(e, y)
        out[:, j] = gather(y)
    return out


@pytest.mark.parametrize("beta", [None, 0.25])
def test_block_mass_bound_and_lanczos(beta):
    """mass="block": λ_max(M⁻¹K)Δt² ≤ 4/safety with the ∞-norm scale, ≈ 4/safety with the
    Lanczos scale (with stiffness damping β: 4/(safety(1 + 2β)), inside the scheme's stability
    limit 4/(1 + 2β)); all converge to K⁻¹F, far faster than the Gershgorin diagonal here."""
    comm = PETSc.COMM_WORLD
    system = stiff_pairs(comm)
    K = system.dense_tangent(np.zeros(system.n))
    u_ref = np.linalg.solve(K, system.load)
    ref = DynamicRelaxationOptions(rtol=1e-10)
    u = system.vec()
    gersh = system.solver(ref).solve(u, system.F.norm())
    assert gersh.converged
    for scale in ("bound", "lanczos"):
        opts = DynamicRelaxationOptions(rtol=1e-10, mass="block", mass_scale=scale, stiffness_damping=beta)
        dr = system.solver(opts, mass_blocks=pair_blocks(system))
        u = system.vec()
        res = dr.solve(u, system.F.norm())
        assert res.converged, res.reason
        assert np.linalg.norm(gather(u) - u_ref) / np.linalg.norm(u_ref) < 1e-8
        M = dense_operator(dr.fictitious_mass.block[0], u)
        assert np.allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        assert np.allclose(np.diag(M), gather(dr.mass))
        lam = np.linalg.eigvals(np.linalg.solve(M, K)).real.max() * opts.time_step**2
        assert lam <= 4 / opts.stability_factor * (1 + 1e-9), (scale, lam)
        if scale == "lanczos":
            assert lam >= 0.98 * 4 / opts.stability_factor, lam
            assert res.iterations * 3 < gersh.iterations, (res.iterations, gersh.iterations)
        u.destroy()


def test_gershgorin_lanczos_scale_is_at_most_one():
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=30)
    u = chain.vec()
    res = chain.solver(DynamicRelaxationOptions(rtol=1e-10, mass_scale="lanczos")).solve(u, chain.F.norm())
    assert res.converged and 0.5 < res.mass_scale <= 1.0, res.mass_scale
    u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(chain.n)), chain.load)
    assert np.linalg.norm(gather(u) - u_ref) / np.linalg.norm(u_ref) < 1e-8


def test_mass_per_solve_false_reuses_the_mass():
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=20)
    dr = chain.solver(DynamicRelaxationOptions(rtol=1e-10, mass_per_solve=False))
    u = chain.vec()
    first = dr.solve(u, chain.F.norm())
    chain.F.scale(2.0)  # a second load step of the (linear) chain
    second = dr.solve(u, chain.F.norm())
    assert first.converged and second.converged
    assert first.mass_assemblies == 1 and second.mass_assemblies == 0
    u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(chain.n)), 2 * chain.load)
    assert np.linalg.norm(gather(u) - u_ref) / np.linalg.norm(u_ref) < 1e-8


def test_block_options_validation():
    for name, bad in (("mass_scale", "tight"), ("lanczos_steps", 1), ("lanczos_steps", 2.0),
                      ("mass_per_solve", 1)):
        with pytest.raises(InputError) as e:
            DynamicRelaxationOptions(**{name: bad})
        assert e.value.field == name
    with pytest.raises(InputError) as e:
        DynamicRelaxationOptions(mass="cfl", mass_scale="lanczos")
    assert e.value.field == "mass_scale"
    chain = fixed_fixed_chain(PETSc.COMM_WORLD, n=4)
    with pytest.raises(InputError) as e:
        chain.solver(DynamicRelaxationOptions(mass="block"))
    assert e.value.field == "mass_blocks"


def test_hopelessly_slow_solve_fails_early_and_restores_u():
    """A long chain (slow lowest mode) with too small an iteration budget: the rate test ends
    the solve at the first check instead of running out the budget."""
    comm = PETSc.COMM_WORLD
    chain = fixed_fixed_chain(comm, n=2000)  # ~15,000 iterations to converge
    u = chain.vec()
    opts = DynamicRelaxationOptions(max_iterations=5000, stagnation_iterations=5000)
    res = chain.solver(opts).solve(u, chain.F.norm())
    assert not res.converged and res.reason.startswith("converging too slowly"), res.reason
    assert res.iterations == 1000 and u.norm() == 0.0
    generous = chain.solver(DynamicRelaxationOptions(max_iterations=100000)).solve(u, chain.F.norm())
    assert generous.converged and generous.iterations > 5000  # the prediction was right


def test_multigrid_mass_solves_the_chain_with_mesh_independent_iterations():
    """mass="multigrid" (a GAMG V-cycle as M⁻¹): the linear chain's solution K⁻¹F, and an
    iteration count bounded as n grows 80-fold, where the Gershgorin mass's grows like n²
    (κ(M⁻¹K) ~ n² for the chain: its lowest mode ω₁ ~ 1/n). Measured at n = 50, 400, 4,000:
    66, 129, 100 serially, 66, 129, 102 on 2 ranks (at n = 400 the hierarchy is two levels, the
    coarse one solved exactly; the chain's is the worst of them)."""
    comm = PETSc.COMM_WORLD
    multigrid = DynamicRelaxationOptions(rtol=1e-10, mass="multigrid", mass_scale="lanczos",
                                         damping="spectral")
    runs = [("multigrid", n, multigrid) for n in (50, 400, 4000)]
    runs += [("gershgorin", n, DynamicRelaxationOptions(rtol=1e-10)) for n in (50, 400)]
    counts = {}
    for name, n, opts in runs:
        chain = fixed_fixed_chain(comm, n=n)
        dr = chain.solver(opts)
        u = chain.vec()
        res = dr.solve(u, chain.F.norm())
        assert res.converged, (name, n, res.reason)
        u_ref = np.linalg.solve(chain.dense_tangent(np.zeros(n)), chain.load)
        assert np.linalg.norm(gather(u) - u_ref) < 1e-8 * np.linalg.norm(u_ref)
        counts[name, n] = res.iterations
        dr.close()
    multigrid_counts = [counts["multigrid", n] for n in (50, 400, 4000)]
    assert max(multigrid_counts) <= 2 * min(multigrid_counts), counts
    assert counts["gershgorin", 400] >= 5 * counts["gershgorin", 50], counts
    assert counts["multigrid", 4000] * 20 < counts["gershgorin", 400], counts


def test_multigrid_mass_scale_and_damping_options():
    """The V-cycle's λ_max(BK) ≤ 1 is the "bound" scale; "spectral" damping needs the Lanczos
    estimate; a multigrid mass needs the tangent."""
    o = DynamicRelaxationOptions(mass="multigrid")
    assert o.mass_scale == "bound"
    with pytest.raises(InputError) as e:
        DynamicRelaxationOptions(mass="multigrid", damping="spectral")
    assert e.value.field == "damping" and "lanczos" in str(e.value)
    with pytest.raises(InputError) as e:
        DynamicRelaxation(lambda u, r: None, None, o, PETSc.COMM_WORLD)
    assert e.value.field == "tangent"
    chain = fixed_fixed_chain(PETSc.COMM_WORLD, n=30)
    dr = chain.solver(DynamicRelaxationOptions(mass="multigrid", mass_scale="lanczos"))
    u = chain.vec()
    assert dr.solve(u, chain.F.norm()).converged
    # θ ≈ λ_max(BK) ≤ 1: the Lanczos scale sits at or below the bound's safety(1 + 2β)·Δt²/4
    scale, factor = dr.fictitious_mass.scale, dr.fictitious_mass.factor  # (β on or off)
    assert 0.5 * factor / 4 < scale <= factor / 4 * (1 + 1e-6), scale
    dr.close()


def test_overdamped_decides_by_the_decay_rate_against_omega():
    """The automatic β's test: ‖R‖ falling at 0.0105 per iteration under ω₀Δt = 0.33 (the
    keratoconus tail: over-damped 30x) switches it on; 0.33 under 0.4 (the 67k mesh, near
    critical) does not; nor a window too short to tell, or a residual of 0."""
    from cornea_fenicsx.solvers.dynamic_relaxation.stiffness_damping import BETA_WINDOW, overdamped

    k = np.arange(2 * BETA_WINDOW + 1)
    assert overdamped(list(np.exp(-0.0105 * k)), [0.33] * len(k), dt=1.0)
    assert not overdamped(list(np.exp(-0.33 * k)), [0.4] * len(k), dt=1.0)
    # the same motion in a fictitious time twice as long per iteration: the same verdicts
    assert overdamped(list(np.exp(-0.0105 * k)), [0.165] * len(k), dt=2.0)
    assert not overdamped(list(np.exp(-0.33 * k)), [0.2] * len(k), dt=2.0)
    assert not overdamped(list(np.exp(-0.0105 * k[:BETA_WINDOW])), [0.33] * BETA_WINDOW, dt=1.0)
    assert not overdamped([1.0] * BETA_WINDOW + [0.0], [0.33] * BETA_WINDOW, dt=1.0)


@pytest.mark.parametrize("scale", ["bound", "lanczos"])
def test_multigrid_mass_floor_is_learnt_per_solve_with_the_bound(scale):
    """A floor rule (a) learnt in one solve (here: set by hand, 100x the scale) binds the next
    solve's V-cycle only for mass_scale = "lanczos", whose estimate may fall short again; with
    the "bound" the next solve starts from the bound of its own tangent: the same scale and
    iterations as a fresh solver (keratoconus with the predictor off: one level's ω²Δt² = 101
    once made the six later levels ~1,000 iterations each)."""
    comm = PETSc.COMM_WORLD
    opts = DynamicRelaxationOptions(rtol=1e-10, mass="multigrid", mass_scale=scale)
    chain = fixed_fixed_chain(comm, n=60)
    dr = chain.solver(opts)
    first = dr.solve(chain.vec(), chain.F.norm())
    dr.fictitious_mass.scale_floor = 100.0 * first.mass_scale
    again = dr.solve(chain.vec(), chain.F.norm())
    dr.close()
    assert first.converged and again.converged
    if scale == "bound":
        assert again.mass_scale == first.mass_scale and again.iterations == first.iterations
    else:
        assert again.mass_scale >= 100.0 * first.mass_scale and again.iterations > 3 * first.iterations
