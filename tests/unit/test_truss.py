"""Truss element (MODEL.md §5): forces and tangents against finite differences of the energy."""

import numpy as np
import pytest

from cornea_fenicsx.constitutive.collagen import Collagen
from cornea_fenicsx.constitutive.crosslink import Crosslink
from cornea_fenicsx.microstructure.truss import truss_energy, truss_forces_and_tangents, truss_state

LAWS = {
    # collagen stretches stay within ±5 %: with k2 = 4000 the law is already exp(10) stiff there
    "collagen": (Collagen(), (0.95, 1.05)),
    "collagen-tension-only": (Collagen(tension_only=True), (1.001, 1.05)),
    # the crosslink across its force peak (λ ≈ 1.109) into the softening branch
    "crosslink": (Crosslink(), (0.8, 1.4)),
}


def random_trusses(rng, n, lam_range):
    """n trusses with random orientations, reference lengths (mm), areas (mm²) and stretches."""
    L = rng.uniform(0.05, 0.5, n)
    A = rng.uniform(1e-4, 1e-2, n)
    lam = rng.uniform(*lam_range, n)
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    xa = rng.uniform(-5, 5, (n, 3))
    return xa, xa + (lam * L)[:, None] * d, L, A, lam


def d5(f, x, i, h):
    """Fourth-order central difference of f (vector-valued) w.r.t. component i of x."""
    def at(t):
        y = x.copy()
        y[i] += t
        return f(y)
    return (-at(2 * h) + 8 * at(h) - 8 * at(-h) + at(-2 * h)) / (12 * h)


@pytest.mark.parametrize("name", LAWS)
def test_single_truss_force_and_tangent_by_finite_differences(name):
    law, lam_range = LAWS[name]
    rng = np.random.default_rng(list(LAWS).index(name))  # reproducible on every rank
    for _ in range(20):
        xa, xb, L, A, _lam = random_trusses(rng, 1, lam_range)
        x0 = np.concatenate([xa[0], xb[0]])
        h = 1e-5 * L[0]  # a 1e-5 change in stretch

        def energy(x):
            return truss_energy(x[None, :3], x[None, 3:], L, A, law.energy)

        def force(x):  # internal force vector (T_a, T_b)
            T_b = truss_forces_and_tangents(x[None, :3], x[None, 3:], L, A, law.stress, law.stiffness).T_b[0]
            return np.concatenate([-T_b, T_b])

        r = truss_forces_and_tangents(xa, xb, L, A, law.stress, law.stiffness)
        f = np.concatenate([-r.T_b[0], r.T_b[0]])
        f_fd = np.array([d5(energy, x0, i, h) for i in range(6)])
        np.testing.assert_allclose(f, f_fd, rtol=1e-6, atol=1e-7 * np.abs(f).max())
        K_fd = np.array([d5(force, x0, j, h) for j in range(6)]).T  # K_ij = d f_i / d x_j
        np.testing.assert_allclose(r.K[0], K_fd, rtol=1e-6, atol=1e-7 * np.abs(r.K[0]).max())


def test_vectorised_matches_one_at_a_time_and_structure():
    law = Crosslink()
    rng = np.random.default_rng(11)
    xa, xb, L, A, lam = random_trusses(rng, 50, (0.8, 1.4))
    r = truss_forces_and_tangents(xa, xb, L, A, law.stress, law.stiffness)
    assert r.T_b.shape == (50, 3) and r.K.shape == (50, 6, 6)
    np.testing.assert_allclose(r.stretch, lam, rtol=1e-12)
    np.testing.assert_allclose(r.force, law.stress(lam) * A, rtol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(r.T_b, axis=1), np.abs(r.force), rtol=1e-12)
    for k in (0, 17, 49):
        rk = truss_forces_and_tangents(xa[k : k + 1], xb[k : k + 1], L[k : k + 1], A[k : k + 1], law.stress, law.stiffness)
        np.testing.assert_allclose(rk.T_b[0], r.T_b[k], rtol=1e-14)
        np.testing.assert_allclose(rk.K[0], r.K[k], rtol=1e-14)
    np.testing.assert_allclose(r.K, np.transpose(r.K, (0, 2, 1)), atol=1e-15)  # symmetric
    np.testing.assert_allclose(r.K[:, :3, :3], -r.K[:, :3, 3:], rtol=0)  # K_ab = −K_aa
    np.testing.assert_allclose(r.K[:, 3:, 3:], r.K[:, :3, :3], rtol=0)  # K_bb = K_aa
    # a rigid translation changes nothing: K (t, t) = 0
    t = np.tile(rng.standard_normal(3), 2)
    assert np.abs(r.K @ t).max() < 1e-12 * np.abs(r.K).max()
    # axial stiffness α = 𝒜 A/L along n
    _, n, _ = truss_state(xa, xb, L)
    Kaa_nn = np.einsum("ij,ijk,ik->i", n, r.K[:, :3, :3], n)
    np.testing.assert_allclose(Kaa_nn, law.stiffness(lam) * A / L, rtol=1e-9, atol=1e-15)


def test_energy_is_sum_and_no_tangent_on_request():
    law = Collagen()
    rng = np.random.default_rng(5)
    xa, xb, L, A, lam = random_trusses(rng, 30, (0.97, 1.03))
    assert truss_energy(xa, xb, L, A, law.energy) == pytest.approx(np.sum(A * L * law.energy(lam)), rel=1e-10)
    r = truss_forces_and_tangents(xa, xb, L, A, law.stress, law.stiffness, want_tangent=False)
    assert r.K is None and r.T_b.shape == (30, 3)


def test_truss_state():
    l, n, lam = truss_state(np.zeros((1, 3)), np.array([[0.0, 3.0, 4.0]]), np.array([2.5]))
    np.testing.assert_allclose(l, [5.0])
    np.testing.assert_allclose(n, [[0.0, 0.6, 0.8]])
    np.testing.assert_allclose(lam, [2.0])
