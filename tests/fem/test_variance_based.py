"""Variance-based fibre model (MODEL.md §7, paper App. B): fourth moment, von Mises moments,
UFL energy against numpy, stress and tangent by finite differences."""

import itertools

import numpy as np
import pytest

import cornea_fenicsx  # noqa: F401  (must precede dolfinx)
import dolfinx
import dolfinx.fem
import dolfinx.mesh
import ufl
from mpi4py import MPI

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.constitutive.variance_based import ConcentrationProfile, VarianceBasedFibres, b_from_kappa, fourth_moment, fourth_moment_coefficients, pseudo_invariants_numpy, second_moment, von_mises_moments
from cornea_fenicsx.fem.fibres import strain_energy as fibre_strain_energy

B_VALUES = [0.0, 0.5, 2.0, 10.0]


def random_unit(rng):
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


def sphere_rule(n_theta=160, n_phi=320):
    """Tensor-product rule on S² in the GLOBAL frame (not aligned with a0): Gauss–Legendre in
    cos θ × uniform φ; exact for spherical harmonics of degree < min(2 n_theta, n_phi)."""
    x, wx = np.polynomial.legendre.leggauss(n_theta)
    phi = 2 * np.pi * np.arange(n_phi) / n_phi
    X, P = np.meshgrid(x, phi, indexing="ij")
    s = np.sqrt(1 - X**2)
    a = np.stack([s * np.cos(P), s * np.sin(P), X], axis=-1).reshape(-1, 3)
    w = np.repeat(wx, n_phi) * (2 * np.pi / n_phi)
    return a, w


SPHERE = sphere_rule()


def sphere_average(b, a0):
    """Weights of ⟨·⟩ for ρ ∝ exp(b(cos 2Θ + 1)), cos Θ = a·a0, normalised on the grid itself."""
    a, w = SPHERE
    c = a @ a0
    rho = np.exp(2 * b * (c**2 - 1))  # = exp(b(cos2Θ + 1)) / e^{2b}; the constant cancels
    wr = w * rho
    return a, wr / wr.sum()


def closed_form(b, a0):
    _, c2, c4 = von_mises_moments(b)
    return fourth_moment(a0, c2, c4)


# --- fourth moment -----------------------------------------------------------------------------


@pytest.mark.parametrize("b", B_VALUES)
def test_fourth_moment_matches_sphere_quadrature(b):
    rng = np.random.default_rng(int(10 * b) + 1)
    for _ in range(3):
        a0 = random_unit(rng)
        a, w = sphere_average(b, a0)
        quad = np.einsum("q,qi,qj,qk,ql->ijkl", w, a, a, a, a)
        np.testing.assert_allclose(closed_form(b, a0), quad, rtol=0, atol=1e-12)
        # and the second moment: H = κ I + (1 − 3κ) A0
        kappa = von_mises_moments(b)[0]
        quad2 = np.einsum("q,qi,qj->ij", w, a, a)
        np.testing.assert_allclose(second_moment(a0, kappa), quad2, atol=1e-12)
        # κ = ¼ ∫ρ sin³Θ dΘ = ½⟨sin²Θ⟩
        assert kappa == pytest.approx(0.5 * np.sum(w * (1 - (a @ a0) ** 2)), abs=1e-12)


@pytest.mark.parametrize("b", B_VALUES)
def test_fourth_moment_is_fully_symmetric_and_contracts_to_H(b):
    a0 = random_unit(np.random.default_rng(5))
    M = closed_form(b, a0)
    for perm in itertools.permutations(range(4)):
        np.testing.assert_allclose(np.transpose(M, perm), M, atol=1e-15)
    kappa = von_mises_moments(b)[0]
    H = second_moment(a0, kappa)
    for pair in ("ijkk->ij", "ikjk->ij", "kijk->ij", "kkij->ij"):
        np.testing.assert_allclose(np.einsum(pair, M), H, atol=1e-14)
    assert np.einsum("iijj->", M) == pytest.approx(1.0, abs=1e-14)  # ⟨|a|⁴⟩ = 1


def test_coefficients_isotropic_and_aligned_limits():
    a, b, g = fourth_moment_coefficients(1 / 3, 1 / 5)
    assert (a, b, g) == pytest.approx((0.2, 0.0, 0.0), abs=1e-15)
    assert fourth_moment_coefficients(1.0, 1.0) == pytest.approx((0.0, 0.0, 1.0), abs=1e-15)
    d = np.eye(3)
    e = np.einsum
    iso = (e("ij,kl->ijkl", d, d) + e("ik,jl->ijkl", d, d) + e("il,jk->ijkl", d, d)) / 15
    np.testing.assert_allclose(fourth_moment([0, 0, 1.0], 1 / 3, 1 / 5), iso, atol=1e-15)


# --- von Mises moments --------------------------------------------------------------------------


def test_von_mises_limits_and_identities():
    k0, c2, c4 = von_mises_moments(0.0)
    assert (k0, c2, c4) == pytest.approx((1 / 3, 1 / 3, 1 / 5), abs=1e-15)
    b = np.array([1e-3, 0.1, 0.5, 1.0, 2.0, 10.0, 100.0, 1e4, 1e7])
    k, c2, c4 = von_mises_moments(b)
    assert k.shape == b.shape
    assert np.all(np.diff(k) < 0) and np.all(k > 0) and np.all(k < 1 / 3)
    np.testing.assert_allclose(k, 0.5 * (1 - c2), rtol=1e-15)
    # integration by parts: ⟨cos⁴⟩ = ⟨cos²⟩ − (3⟨cos²⟩ − 1)/(4b), independent of the quadrature
    big = b >= 0.1
    np.testing.assert_allclose(c4[big], (c2 - (3 * c2 - 1) / (4 * b))[big], atol=1e-14)
    # b → ∞: κ ≈ 1/(4b)
    assert 4 * b[-1] * k[-1] == pytest.approx(1.0, rel=1e-6)
    assert von_mises_moments(1e-12)[0] == pytest.approx(1 / 3, abs=1e-12)
    # brute-force high-order Gauss–Legendre for moderate b
    x, w = np.polynomial.legendre.leggauss(800)
    x, w = 0.5 * (x + 1), 0.5 * w
    for bb in (0.5, 2.0, 10.0):
        wt = w * np.exp(2 * bb * (x**2 - 1))
        ref = ((wt * x**2).sum() / wt.sum(), (wt * x**4).sum() / wt.sum())
        assert von_mises_moments(bb)[1:] == pytest.approx(ref, abs=1e-12)
    assert np.shape(von_mises_moments(np.ones((2, 3)))[2]) == (2, 3)


def test_b_from_kappa_roundtrip():
    for k in (0.3, 0.15, 0.05, 1e-3):
        assert von_mises_moments(b_from_kappa(k))[0] == pytest.approx(k, rel=1e-10)
    assert b_from_kappa(1 / 3) == 0.0


# --- the variance σ² ---------------------------------------------------------------------------


def random_C(rng, amp=0.3):
    while True:
        F = np.eye(3) + amp * rng.standard_normal((3, 3))
        if np.linalg.det(F) > 0.2:
            Cb = np.linalg.det(F) ** (-2 / 3) * F.T @ F
            return F, Cb


@pytest.mark.parametrize("b", B_VALUES)
def test_mean_and_variance_of_I4_match_sphere_quadrature(b):
    rng = np.random.default_rng(11 + int(b))
    kappa, _, c4 = von_mises_moments(b)
    for _ in range(3):
        a0 = random_unit(rng)
        _, C = random_C(rng)
        a, w = sphere_average(b, a0)
        i4 = np.einsum("qi,ij,qj->q", a, C, a)
        mean = np.sum(w * i4)
        var = np.sum(w * (i4 - mean) ** 2)
        i4s, s2 = pseudo_invariants_numpy(C, a0, kappa, c4)
        assert i4s == pytest.approx(mean, abs=1e-12)
        assert s2 == pytest.approx(var, abs=1e-12)


def test_isotropic_variance():
    rng = np.random.default_rng(3)
    for _ in range(5):
        _, C = random_C(rng)
        dev = C - np.trace(C) / 3 * np.eye(3)
        i4s, s2 = pseudo_invariants_numpy(C, random_unit(rng), 1 / 3, 1 / 5)
        assert i4s == pytest.approx(np.trace(C) / 3, rel=1e-14)
        assert s2 == pytest.approx(2 / 15 * np.sum(dev * dev), rel=1e-12)  # independent of a0


def test_variance_vanishes_for_aligned_fibres_and_at_identity():
    rng = np.random.default_rng(4)
    a0 = random_unit(rng)
    _, C = random_C(rng)
    i4s, s2 = pseudo_invariants_numpy(C, a0, 0.0, 1.0)
    assert i4s == pytest.approx(a0 @ C @ a0, rel=1e-14)
    assert abs(s2) < 1e-14
    for b in B_VALUES:
        kappa, _, c4 = von_mises_moments(b)
        i4s, s2 = pseudo_invariants_numpy(np.eye(3), a0, kappa, c4)
        assert i4s == pytest.approx(1.0, abs=1e-14) and abs(s2) < 1e-14


# --- UFL energy, evaluated by assembling over a unit cube (volume 1) -------------------------


@pytest.fixture(scope="module")
def cube():
    # COMM_SELF: every rank checks the same thing on its own, serially or under mpirun.
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_SELF, 1, 1, 1, dolfinx.mesh.CellType.hexahedron)
    c = {
        "F": dolfinx.fem.Constant(mesh, np.eye(3)),
        "a1": dolfinx.fem.Constant(mesh, np.array([1.0, 0.0, 0.0])),
        "a2": dolfinx.fem.Constant(mesh, np.array([0.0, 1.0, 0.0])),
        "k1": dolfinx.fem.Constant(mesh, 0.1),
        "k2": dolfinx.fem.Constant(mesh, 0.1),
        "c41": dolfinx.fem.Constant(mesh, 0.7),
        "c42": dolfinx.fem.Constant(mesh, 0.7),
        "s": dolfinx.fem.Constant(mesh, 1.0),
        "W": dolfinx.fem.Constant(mesh, np.zeros((3, 3))),
        "V": dolfinx.fem.Constant(mesh, np.zeros((3, 3))),
    }
    c["t"] = dolfinx.fem.Constant(mesh, 0.0)
    dx = ufl.dx(domain=mesh, metadata={"quadrature_degree": 1})
    law = VarianceBasedFibres()
    # G = F + t V, t = 0 when evaluated: P = ∂Ψ/∂G by ufl.diff, and the tangent W : ∂P/∂F : V as
    # the second ufl.diff, along t (a directional derivative; the full rank-4 ufl.diff gives the
    # same number but a ~30 s compile). Varying t also gives the finite differences along V.
    tv = ufl.variable(c["t"])
    G = ufl.variable(c["F"] + tv * c["V"])
    psi = fibre_strain_energy(law, G, [c["a1"], c["a2"]], [c["k1"], c["k2"]], [c["c41"], c["c42"]], c["s"])
    PW = ufl.inner(ufl.diff(psi, G), c["W"])
    F = c["F"]
    Cbar = ufl.det(F) ** (-2.0 / 3.0) * F.T * F
    single = sum(
        law.k1_MPa / (2 * law.k2) * ufl.exp(law.k2 * (ufl.dot(a, Cbar * a) - 1.0) ** 2)
        for a in (c["a1"], c["a2"])
    )
    forms = {
        "psi": dolfinx.fem.form(psi * dx),
        "single": dolfinx.fem.form(single * dx),
        "PW": dolfinx.fem.form(PW * dx),
        "WTV": dolfinx.fem.form(ufl.diff(PW, tv) * dx),
    }
    return law, c, forms


def _eval(form):
    return dolfinx.fem.assemble_scalar(form)


def _set_state(c, F, a1, a2, b1, b2, scale=1.0):
    c["F"].value[:] = F
    c["a1"].value[:] = a1
    c["a2"].value[:] = a2
    k1, _, c41 = von_mises_moments(b1)
    k2, _, c42 = von_mises_moments(b2)
    c["k1"].value, c["c41"].value = k1, c41
    c["k2"].value, c["c42"].value = k2, c42
    c["s"].value = scale
    return [k1, k2], [c41, c42]


def test_aligned_limit_is_single_fibre_energy(cube):
    law, c, forms = cube
    rng = np.random.default_rng(21)
    for _ in range(5):
        F, _ = random_C(rng, amp=0.03)
        a1, a2 = random_unit(rng), random_unit(rng)
        _set_state(c, F, a1, a2, 0.0, 0.0)
        for k, c4 in (("k1", "c41"), ("k2", "c42")):  # κ = 0, ⟨cos²⟩ = ⟨cos⁴⟩ = 1
            c[k].value, c[c4].value = 0.0, 1.0
        single = _eval(forms["single"])
        assert _eval(forms["psi"]) == pytest.approx(single, rel=1e-12)
        # numpy forms σ² = C̄:M:C̄ − (H:C̄)² literally: its O(1e-16) cancellation error is
        # amplified by K* ≈ 1e4 here, hence the looser tolerance (UFL uses D = C̄ − I).
        assert law.energy_numpy(F, [a1, a2], 0.0, 1.0) == pytest.approx(single, rel=1e-10)


def test_ufl_energy_matches_numpy(cube):
    law, c, forms = cube
    rng = np.random.default_rng(8)
    for _ in range(8):
        F, _ = random_C(rng, amp=0.03)
        a1, a2 = random_unit(rng), random_unit(rng)
        scale = rng.uniform(0.0, 1.0)
        kap, c4 = _set_state(c, F, a1, a2, rng.uniform(0, 8), rng.uniform(0, 8), scale)
        ref = law.energy_numpy(F, np.array([a1, a2]), kap, c4, scale)
        assert _eval(forms["psi"]) == pytest.approx(ref, rel=1e-10)


def test_energy_at_identity_and_options():
    law = VarianceBasedFibres()
    a = np.eye(3)[:2]
    k, _, c4 = von_mises_moments(2.0)
    # the paper's form (no −1): the constant k1/(2k2) per family remains at F = I
    assert law.energy_numpy(np.eye(3), a, k, c4) == pytest.approx(2 * 0.2 / 1020, rel=1e-14)
    zero = VarianceBasedFibres(zero_at_identity=True)
    assert abs(zero.energy_numpy(np.eye(3), a, k, c4)) < 1e-16
    F, _ = random_C(np.random.default_rng(2), amp=0.05)
    psi = law.energy_numpy(F, a, k, c4)
    assert law.energy_numpy(F, a, k, c4, scale=0.3) == pytest.approx(0.3 * psi)
    assert law.scaled(0.5).energy_numpy(F, a, k, c4) == pytest.approx(0.5 * psi)
    assert psi - zero.energy_numpy(F, a, k, c4) == pytest.approx(2 * 0.2 / 1020)


def d_central(f, h):
    """Fourth-order (5-point) central difference of f(t) at t = 0."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


def _unit_matrix(i, j):
    E = np.zeros((3, 3))
    E[i, j] = 1.0
    return E


def test_stress_is_derivative_of_numpy_energy(cube):
    law, c, forms = cube
    rng = np.random.default_rng(13)
    for _ in range(3):
        F, _ = random_C(rng, amp=0.05)
        a1, a2 = random_unit(rng), random_unit(rng)
        kap, c4 = _set_state(c, F, a1, a2, rng.uniform(0, 6), rng.uniform(0, 6), 0.7)
        dirs = np.array([a1, a2])
        P = np.zeros((3, 3))
        for i, j in itertools.product(range(3), range(3)):
            c["W"].value[:] = _unit_matrix(i, j)
            P[i, j] = _eval(forms["PW"])
        fd = np.zeros((3, 3))
        for i, j in itertools.product(range(3), range(3)):
            E = _unit_matrix(i, j)
            fd[i, j] = d_central(lambda t: law.energy_numpy(F + t * E, dirs, kap, c4, 0.7), 1e-5)
        scale = np.abs(P).max()
        assert scale > 1e-3  # a non-trivial stress
        np.testing.assert_allclose(P, fd, rtol=0, atol=1e-7 * scale)


def test_tangent_is_derivative_of_stress(cube):
    law, c, forms = cube
    rng = np.random.default_rng(17)
    F, _ = random_C(rng, amp=0.05)
    _set_state(c, F, random_unit(rng), random_unit(rng), 1.5, 4.0, 0.9)

    def PW_at(t):
        c["t"].value = t
        return _eval(forms["PW"])

    cases = [(rng.standard_normal((3, 3)), rng.standard_normal((3, 3))) for _ in range(2)]
    for _ in range(4):  # a few single components dP_ij/dF_kl
        i, j, k, l = rng.integers(0, 3, size=4)
        cases.append((_unit_matrix(i, j), _unit_matrix(k, l)))
    for W, V in cases:
        c["W"].value[:] = W
        c["V"].value[:] = V
        c["t"].value = 0.0
        exact = _eval(forms["WTV"])
        fd = d_central(PW_at, 1e-5)
        c["t"].value = 0.0
        assert abs(exact) > 1e-6
        assert exact == pytest.approx(fd, rel=1e-6)


# --- concentration profile and validation -------------------------------------------------


def test_concentration_profile():
    p = ConcentrationProfile()
    assert p.radius_mm == 5.3
    k_centre, k_limbus = von_mises_moments(p.b_centre)[0], von_mises_moments(p.b_limbus)[0]
    assert k_centre == pytest.approx(0.15, abs=1e-3) and k_limbus == pytest.approx(0.05, abs=1e-3)
    r = np.array([0.0, 2.65, 5.3, 7.0])
    expected = [p.b_centre, 0.5 * (p.b_centre + p.b_limbus), p.b_limbus, p.b_limbus]
    np.testing.assert_allclose(p.b_at(r), expected)
    assert isinstance(p.b_at(1.0), float)
    kappa, c2, c4 = p.moments_at(r)
    assert kappa.shape == (4,) and np.all(np.diff(kappa) <= 0)
    q = ConcentrationProfile.from_kappa(0.2, 0.02, radius_mm=6.0)
    assert von_mises_moments(q.b_centre)[0] == pytest.approx(0.2, rel=1e-9)
    assert von_mises_moments(q.b_limbus)[0] == pytest.approx(0.02, rel=1e-9)
    assert ConcentrationProfile(b_centre=1, b_limbus=2).b_centre == 1.0


def VB_UFL(kappa, mean_cos4):
    a0 = ufl.as_vector([1.0, 0.0, 0.0])
    return fibre_strain_energy(VarianceBasedFibres(), ufl.Identity(3), [a0], kappa, mean_cos4)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: VarianceBasedFibres(k1_MPa=-0.1), "k1_MPa"),
        (lambda: VarianceBasedFibres(k2=0.0), "k2"),
        (lambda: VarianceBasedFibres(k2=float("nan")), "k2"),
        (lambda: VarianceBasedFibres(k1_MPa="0.2"), "k1_MPa"),
        (lambda: VarianceBasedFibres(zero_at_identity=1), "zero_at_identity"),
        (lambda: ConcentrationProfile(b_centre=-1.0), "b_centre"),
        (lambda: ConcentrationProfile(b_limbus=float("inf")), "b_limbus"),
        (lambda: ConcentrationProfile(radius_mm=0.0), "radius_mm"),
        (lambda: ConcentrationProfile().b_at(-1.0), "r_mm"),
        (lambda: ConcentrationProfile.from_kappa(0.5, 0.05), "kappa_centre"),
        (lambda: ConcentrationProfile.from_kappa(0.1, 0.0), "kappa_limbus"),
        (lambda: von_mises_moments(-0.5), "b"),
        (lambda: von_mises_moments([1.0, np.nan]), "b"),
        (lambda: b_from_kappa(0.4), "kappa"),
        (lambda: fourth_moment([1.0, 1.0, 0.0], 0.5, 0.3), "a0"),
        (lambda: fourth_moment([1.0, 0.0, 0.0], 1.2, 1.0), "mean_cos2"),
        (lambda: fourth_moment([1.0, 0.0, 0.0], 0.5, 0.6), "mean_cos4"),
        (lambda: fourth_moment([1.0, 0.0, 0.0], 0.5, 0.2), "mean_cos4"),
        (lambda: second_moment([0.0, 0.0, 1.0], 0.4), "kappa"),
        (lambda: VarianceBasedFibres().energy_numpy(-np.eye(3), [1.0, 0, 0], 0.1, 0.7), "F"),
        (lambda: VarianceBasedFibres().energy_numpy(np.eye(3), np.eye(3)[:2], [0.1], 0.7), "kappa"),
        (lambda: fibre_strain_energy(VarianceBasedFibres(), ufl.Identity(3), [], 0.1, 0.7), "a0_list"),
        (lambda: VB_UFL(kappa=0.5, mean_cos4=0.7), "kappa"),
        (lambda: VB_UFL(kappa=0.1, mean_cos4=0.1), "mean_cos4"),  # needs ⟨cos⁴⟩ ≥ 0.8²
        (lambda: VB_UFL(kappa=[0.1, 0.1], mean_cos4=0.7), "kappa"),  # one family, two values
    ],
)
def test_validation(make, field):
    with pytest.raises(InputError) as err:
        make()
    assert err.value.field == field
