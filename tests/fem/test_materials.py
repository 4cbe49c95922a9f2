"""Constitutive laws (MODEL.md §4): derivatives by finite differences, paper values, the UFL matrix."""

import numpy as np
import pytest

import cornea_fenicsx  # noqa: F401  (must precede dolfinx)
import dolfinx
import dolfinx.fem
import ufl
from mpi4py import MPI

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.constitutive.collagen import Collagen
from cornea_fenicsx.constitutive.crosslink import Crosslink, paper_printed_crosslink_stiffness
from cornea_fenicsx.constitutive.mooney_rivlin import MooneyRivlinMatrix
from cornea_fenicsx.fem import ecm


def d_central(f, lam, h):
    """Fourth-order central difference (5-point): truncation ~h⁴, so h = 1e-5 keeps both the
    truncation and the round-off well below 1e-6 relative even for k2 = 4000."""
    return (-f(lam + 2 * h) + 8 * f(lam + h) - 8 * f(lam - h) + f(lam - 2 * h)) / (12 * h)


H = 1e-5

# Collagen with k2 = 4000 only over λ ∈ [0.9, 1.1]: exp(k2 (λ−1)²) is exp(40) ≈ 2e17 at the ends
# already, exp(360) at λ = 0.7 and inf (overflow) at λ = 1.5, so wider ranges test float
# overflow, not the law. The crosslink is well behaved over the whole [0.7, 1.5].
LAWS = [
    pytest.param(Collagen(), np.linspace(0.9, 1.1, 201), id="collagen"),
    pytest.param(Collagen(k1_MPa=0.2, k2=510.0), np.linspace(0.8, 1.2, 201), id="collagen-soft"),
    pytest.param(Collagen(k2=0.0), np.linspace(0.7, 1.5, 161), id="collagen-linear"),
    pytest.param(Crosslink(), np.linspace(0.7, 1.5, 161), id="crosslink"),
    pytest.param(Crosslink(epsilon_MPa=0.03, a=3.0), np.linspace(0.7, 1.5, 161), id="crosslink-a3"),
    # a whole exponent takes repeated squaring in the stress, any other pow
    pytest.param(Crosslink(a=2.5), np.linspace(0.7, 1.5, 161), id="crosslink-a2.5"),
    pytest.param(Crosslink(a=13.0), np.linspace(0.8, 1.3, 101), id="crosslink-a13"),
]


@pytest.mark.parametrize("law, lam", LAWS)
def test_stress_and_stiffness_are_derivatives(law, lam):
    # rtol 1e-6; the absolute floor is the stress of a 1e-9 strain, needed where P or 𝒜 is 0.
    atol = 1e-9 * float(law.stiffness(1.0))
    np.testing.assert_allclose(d_central(law.energy, lam, H), law.stress(lam), rtol=1e-6, atol=atol)
    np.testing.assert_allclose(d_central(law.stress, lam, H), law.stiffness(lam), rtol=1e-6, atol=atol)


def test_tension_only_collagen_derivatives_away_from_the_kink():
    law = Collagen(tension_only=True)
    lam = np.linspace(0.9, 1.1, 201)
    lam = lam[np.abs(lam - 1.0) > 3 * H]  # 𝒜 jumps from 0 to k1 at λ = 1
    atol = 1e-9 * law.k1_MPa
    np.testing.assert_allclose(d_central(law.energy, lam, H), law.stress(lam), rtol=1e-6, atol=atol)
    np.testing.assert_allclose(d_central(law.stress, lam, H), law.stiffness(lam), rtol=1e-6, atol=atol)


def test_reference_values():
    c, x = Collagen(), Crosslink()
    assert c.energy(1.0) == 0.0 and c.stress(1.0) == 0.0 and c.stiffness(1.0) == pytest.approx(1.8)
    assert x.energy(1.0) == pytest.approx(-0.01)  # normalised ψ(1) = −ε
    assert x.stress(1.0) == 0.0
    assert x.stiffness(1.0) == pytest.approx(2 * 6**2 * 0.01)
    assert np.asarray(c.stress([[1.0, 1.01]])).shape == (1, 2)  # vectorised, shape kept


def test_paper_printed_crosslink_stiffness_is_wrong_away_from_one():
    x = Crosslink()
    printed = lambda lam: paper_printed_crosslink_stiffness(lam, x.epsilon_MPa, x.a)  # noqa: E731
    assert printed(1.0) == pytest.approx(2 * x.a**2 * x.epsilon_MPa, rel=1e-14)
    assert x.stiffness(1.0) == pytest.approx(printed(1.0), rel=1e-14)
    assert x.stiffness(1.1) == pytest.approx(0.0189, abs=5e-5)
    assert printed(1.1) == pytest.approx(-0.0055, abs=5e-5)
    # and finite differences of P side with the exact tangent, not the printed one
    fd = d_central(x.stress, 1.1, H)
    assert fd == pytest.approx(float(x.stiffness(1.1)), rel=1e-6)
    assert abs(fd - printed(1.1)) > 0.02


def test_crosslink_force_peak():
    x = Crosslink()
    lp = x.peak_stretch
    assert lp == pytest.approx(1.1087, abs=1e-4)
    assert x.stress(lp) == pytest.approx(0.0269, abs=1e-4)
    assert abs(x.stiffness(lp)) < 1e-14
    assert x.stiffness(lp - 1e-3) > 0 > x.stiffness(lp + 1e-3)
    lam = np.linspace(1.0, 1.5, 5001)
    assert lam[np.argmax(x.stress(lam))] == pytest.approx(lp, abs=1e-4)


def test_tension_only_collagen():
    paper, fibre = Collagen(), Collagen(tension_only=True)
    comp = np.linspace(0.9, 0.9999, 50)
    for f in ("energy", "stress", "stiffness"):
        assert np.all(getattr(fibre, f)(comp) == 0.0)
    # the default is the paper's law in compression too: odd P, even ψ and 𝒜 about λ = 1
    s = comp - 1.0
    np.testing.assert_allclose(paper.stress(comp), 1.8 * s * np.exp(4000 * s**2), rtol=1e-14)
    assert np.all(paper.stress(comp) < 0)
    np.testing.assert_allclose(paper.stress(comp), -paper.stress(2.0 - comp), rtol=1e-12)
    np.testing.assert_allclose(paper.stiffness(comp), paper.stiffness(2.0 - comp), rtol=1e-12)
    tens = np.linspace(1.0, 1.1, 50)
    for f in ("energy", "stress", "stiffness"):
        np.testing.assert_array_equal(getattr(fibre, f)(tens), getattr(paper, f)(tens))


def test_scaled_laws():
    lam = np.linspace(0.95, 1.05, 11)
    np.testing.assert_allclose(Collagen().scaled(0.25).stress(lam), 0.25 * Collagen().stress(lam))
    np.testing.assert_allclose(Crosslink().scaled(0.5).stiffness(lam), 0.5 * Crosslink().stiffness(lam))


@pytest.mark.parametrize(
    "cls, kwargs, field",
    [
        (Collagen, {"k1_MPa": -1.0}, "k1_MPa"),
        (Collagen, {"k2": -1.0}, "k2"),
        (Collagen, {"k1_MPa": float("nan")}, "k1_MPa"),
        (Collagen, {"k2": float("inf")}, "k2"),
        (Collagen, {"k1_MPa": "1.8"}, "k1_MPa"),
        (Collagen, {"tension_only": 1}, "tension_only"),
        (Crosslink, {"epsilon_MPa": -0.01}, "epsilon_MPa"),
        (Crosslink, {"a": 0.0}, "a"),
        (Crosslink, {"a": True}, "a"),
        (MooneyRivlinMatrix, {"bulk_MPa": 0.0}, "bulk_MPa"),
        (MooneyRivlinMatrix, {"mu1_MPa": float("nan")}, "mu1_MPa"),
        (MooneyRivlinMatrix, {"mu2_MPa": -0.002}, "mu2_MPa"),
    ],
)
def test_validation(cls, kwargs, field):
    with pytest.raises(InputError) as err:
        cls(**kwargs)
    assert err.value.field == field


def test_defaults_are_table_2():
    assert Collagen() == Collagen(1.8, 4000.0, False)
    assert Crosslink() == Crosslink(0.01, 6.0)
    m = MooneyRivlinMatrix()
    assert (m.mu1_MPa, m.mu2_MPa, m.bulk_MPa) == (0.0015, -0.0014, 5.0)  # negative μ2 allowed
    assert isinstance(Collagen(k1_MPa=2).k1_MPa, float)


# --- UFL matrix energy, evaluated by assembling over a unit cube (volume 1) -------------------


def psi_numpy(m, F, scale=1.0):
    J = np.linalg.det(F)
    Cb = J ** (-2 / 3) * F.T @ F
    I1 = np.trace(Cb)
    I2 = 0.5 * (I1**2 - np.trace(Cb @ Cb))
    vol = m.bulk_MPa / 4 * (J**2 - 1 - 2 * np.log(J))
    return vol, scale * (m.mu1_MPa / 2 * (I1 - 3) + m.mu2_MPa / 2 * (I2 - 3))


@pytest.fixture(scope="module")
def cube():
    # COMM_SELF: every rank checks the same thing on its own, serially or under mpirun.
    mesh = dolfinx.mesh.create_unit_cube(MPI.COMM_SELF, 1, 1, 1, dolfinx.mesh.CellType.hexahedron)
    F = dolfinx.fem.Constant(mesh, np.eye(3))
    s = dolfinx.fem.Constant(mesh, 1.0)
    dx = ufl.dx(domain=mesh, metadata={"quadrature_degree": 1})
    m = MooneyRivlinMatrix()
    forms = {
        "total": dolfinx.fem.form(ecm.strain_energy(m, F, s) * dx),
        "vol": dolfinx.fem.form(ecm.volumetric_energy(m, ufl.det(F)) * dx),
        "iso": dolfinx.fem.form(ecm.isochoric_energy(m, F, s) * dx),
    }
    return m, F, s, forms


def _eval(form):
    return dolfinx.fem.assemble_scalar(form)


def random_F(rng):
    while True:
        F = np.eye(3) + 0.3 * rng.standard_normal((3, 3))
        if np.linalg.det(F) > 0.2:
            return F


def test_matrix_energy_zero_at_identity(cube):
    m, F, s, forms = cube
    F.value[:] = np.eye(3)
    s.value = 1.0
    assert abs(_eval(forms["total"])) < 1e-15


def test_matrix_energy_matches_numpy(cube):
    m, F, s, forms = cube
    rng = np.random.default_rng(7)
    for _ in range(10):
        Fv = random_F(rng)
        scale = rng.uniform(0.0, 1.0)
        F.value[:] = Fv
        s.value = scale
        vol, iso = psi_numpy(m, Fv, scale)
        assert _eval(forms["vol"]) == pytest.approx(vol, rel=1e-12, abs=1e-15)
        assert _eval(forms["iso"]) == pytest.approx(iso, rel=1e-10, abs=1e-15)
        assert _eval(forms["total"]) == pytest.approx(vol + iso, rel=1e-12, abs=1e-15)


def test_matrix_damage_scale_leaves_volumetric_part(cube):
    m, F, s, forms = cube
    Fv = random_F(np.random.default_rng(3))
    F.value[:] = Fv
    s.value = 0.0
    vol, _ = psi_numpy(m, Fv)
    assert _eval(forms["total"]) == pytest.approx(vol, rel=1e-12)
    assert _eval(forms["iso"]) == 0.0


def test_matrix_isochoric_part_ignores_pure_dilatation(cube):
    m, F, s, forms = cube
    F.value[:] = 1.1 * np.eye(3)
    s.value = 1.0
    assert abs(_eval(forms["iso"])) < 1e-15
    assert _eval(forms["vol"]) == pytest.approx(5.0 / 4 * (1.1**6 - 1 - 2 * np.log(1.1**3)), rel=1e-12)


def test_matrix_closed_form_stresses_are_the_energy_derivatives(cube):
    """isochoric_stress / volumetric_stress (used by the residual) equal dΨ/dF, checked
    against complex-step derivatives of the numpy energy, damage scale included."""
    m, F, s, _ = cube
    mesh = F.ufl_domain()
    E = dolfinx.fem.Constant(mesh, np.zeros((3, 3)))
    dx = ufl.dx(domain=mesh, metadata={"quadrature_degree": 1})
    iso = dolfinx.fem.form(ufl.inner(ecm.isochoric_stress(m, F, s), E) * dx)
    vol = dolfinx.fem.form(ufl.inner(ecm.volumetric_stress(m, F), E) * dx)
    rng = np.random.default_rng(11)
    h = 1e-30
    for _ in range(5):
        Fv = random_F(rng)
        scale = rng.uniform(0.2, 1.0)
        F.value[:] = Fv
        s.value = scale
        for i in range(3):
            for j in range(3):
                dF = np.zeros((3, 3), dtype=complex)
                dF[i, j] = 1j * h
                v_ref, i_ref = (x.imag / h for x in psi_numpy(m, Fv + dF, scale))
                E.value[:] = 0.0
                E.value[i, j] = 1.0
                assert _eval(vol) == pytest.approx(v_ref, rel=1e-11, abs=1e-14)
                assert _eval(iso) == pytest.approx(i_ref, rel=1e-10, abs=1e-16)
