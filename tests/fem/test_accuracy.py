"""Verification and accuracy (docs/accuracy.md): the ECM against the analytic thick sphere,
volumetric locking, the unit cell's shape-factor effect (paper Fig. 4B) and the discretisation
dependence of the coupled model (paper Fig. 5). Small meshes only; the benchmark
(benchmarks/accuracy.py) and the demo (demos/discretisation_study.py) go finer."""

import warnings

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.constitutive.materials import Materials
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid, shape_factors
from cornea_fenicsx.constitutive.mooney_rivlin import MooneyRivlinMatrix
from cornea_fenicsx.fem.parameters import LIMBUS_KINDS
from cornea_fenicsx.workflows.scene import LoadingParameters
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp
from cornea_fenicsx.microstructure.unit_cell import equibiaxial_response, make_unit_cell
from cornea_fenicsx.analysis.verification import ThickSphere, linear_apex_response, observed_order, richardson, solve_pressures, spherical_cap_geometry

R_O, T = 7.5, 2.0                      # the verification shell: R_o = 7.5 mm, R_i = 5.5 mm
MU, K = 0.05, 5.0                      # K / mu = 100, mu2 = 0 (elliptic; see verification.py)
P_SHELL = 0.012                        # MPa: 0.64 of the inflation curve's pressure maximum
LEVELS = [0.5 * P_SHELL, P_SHELL]


@pytest.fixture(scope="module")
def exact_shell():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ThickSphere(R_O - T, R_O, MU, 0.0, K).outer_displacement(P_SHELL)


# -- the analytic reference itself ------------------------------------------------------------
def test_thick_sphere_reference_is_converged_and_has_the_lame_limit():
    sphere = ThickSphere(R_O - T, R_O, MU, 0.0, K)
    stretch = np.array([1.02, 1.06])
    p = sphere.pressure(stretch)
    np.testing.assert_allclose(sphere.pressure(stretch, steps=2000), p, rtol=1e-9)
    # small strain: Lame's thick sphere, bulk modulus K, shear modulus mu1 + mu2
    small = 1.0 + 1e-5
    assert (small - 1) * R_O == pytest.approx(sphere.linear_outer_displacement(sphere.pressure(small)), rel=1e-4)
    # the inverse relation and the inflation curve's softening towards its pressure maximum
    assert sphere.outer_stretch(p[0]) == pytest.approx(stretch[0], rel=1e-12)
    assert p[1] < 3 * p[0]


def test_spherical_cap_columns_are_radial_and_limbus_is_a_cone():
    grid = build_grid(spherical_cap_geometry(R_O, T), MeshParameters(8, 3, "full"))
    centre = np.array([0.0, 0.0, -R_O])
    radius = np.linalg.norm(grid.nodes - centre, axis=1)
    s = grid.node_ijs[:, 2]
    np.testing.assert_allclose(radius[s == 3], R_O, rtol=1e-12)
    np.testing.assert_allclose(radius[s == 0], R_O - T, rtol=1e-12)
    # every column (i, j) lies on one ray from the centre
    e = (grid.nodes - centre) / radius[:, None]
    top = {tuple(ij): k for k, ij in enumerate(grid.node_ijs[:, :2]) if s[k] == 3}
    for k in range(len(grid.nodes)):
        np.testing.assert_allclose(e[k], e[top[tuple(grid.node_ijs[k, :2])]], atol=1e-12)


def test_roller_is_a_limbus_kind_of_the_scene():
    assert "roller" in LIMBUS_KINDS
    assert LoadingParameters(limbus="roller").limbus == "roller"


# -- the shell against the analytic relation --------------------------------------------------
def _cap_model(small_model, n_m, n_l, element, matrix):
    """analysis.verification.spherical_cap_model(n_m, n_l, element, matrix) on the session's
    shared mesh of the spherical cap: ecm-only, quarter, the 'roller' limbus."""
    return small_model(kind="ecm-only", element=element, limbus="roller", materials=Materials(matrix=matrix),
                       n_meridian=n_m, n_layers=n_l, symmetry="quarter", geometry=spherical_cap_geometry())


def _shell_errors(small_model, element, meshes, exact):
    errors = []
    for n_m, n_l in meshes:
        model = _cap_model(small_model, n_m, n_l, element, MooneyRivlinMatrix(MU, 0.0, K))
        u, _ = solve_pressures(model, LEVELS)
        errors.append((u[-1] - exact) / exact)
    return np.array(errors)


def test_shell_q1_sri_matches_the_thick_sphere_at_second_order(exact_shell, small_model):
    """Meshes (N_M, N_L) = (6 N_L, N_L): cells of aspect ~1, h = t / N_L."""
    err = _shell_errors(small_model, "q1-sri", [(6, 1), (18, 3), (30, 5)], exact_shell)
    assert abs(err[-1]) < 0.005, err
    assert np.all(np.diff(np.abs(err)) < 0), err
    order = observed_order([1, 1 / 3, 1 / 5], err)
    assert order[-1] > 1.8, (err, order)


def test_shell_q2_matches_the_thick_sphere(exact_shell, small_model):
    err = _shell_errors(small_model, "q2", [(6, 1), (18, 3)], exact_shell)
    assert abs(err[-1]) < 0.005, err
    assert observed_order([1, 1 / 3], err)[0] > 1.8, err  # O(h^2): the geometry is trilinear


def test_shell_q1_converges_but_locks_volumetrically(exact_shell, small_model):
    """The paper's element: already at K/mu = 100 (nu = 0.495) it is far too stiff."""
    err = _shell_errors(small_model, "q1", [(18, 3), (30, 5)], exact_shell)
    assert err[0] < -0.2 and err[1] < -0.08, err        # too stiff
    assert observed_order([1 / 3, 1 / 5], err)[0] > 1.5, err


def test_q1_locks_completely_at_the_papers_bulk_ratio(small_model):
    """K/mu = 5e4 (Table 2's K and mu1 + mu2 = 1e-4), linear response: Q1 with 2x2x2 Gauss
    gives < 3 % of the displacement; Q1 with the volumetric term at one point is within 1 %."""
    mat = MooneyRivlinMatrix(1e-4, 0.0, 5.0)
    lame = ThickSphere(R_O - T, R_O, 1e-4, 0.0, 5.0).linear_outer_displacement(1.0)
    ratio = {el: linear_apex_response(_cap_model(small_model, 18, 3, el, mat), 1e-10) / lame
             for el in ("q1", "q1-sri")}
    assert ratio["q1"] < 0.03, ratio
    assert abs(ratio["q1-sri"] - 1) < 0.01, ratio


def test_richardson_recovers_order_and_limit():
    h = np.array([1 / 3, 1 / 5, 1 / 7])
    u_star, q, _ = richardson(h, 2.0 - 0.7 * h**1.6)
    assert u_star == pytest.approx(2.0, rel=1e-10) and q == pytest.approx(1.6, rel=1e-8)
    with pytest.raises(ValueError):
        richardson(h, [1.0, 1.1, 1.05])


# -- the unit cell (Fig. 4B) ------------------------------------------------------------------
def test_unit_cell_geometry_and_trusses():
    cell = make_unit_cell(2.0)
    assert cell.facet_area == pytest.approx(1.0) and cell.L_ip / cell.L_op == pytest.approx(2.0)
    assert int(np.sum(cell.kind == 0)) == 4                # 2 collagen on each face
    assert cell.area[cell.body_diagonal] == pytest.approx(np.ones(4))
    assert cell.area[~cell.body_diagonal] == pytest.approx(np.full(12, 0.5))


@pytest.mark.parametrize("stretch", [1.02, 1.04])
def test_unit_cell_softens_as_f_decreases(stretch):
    force = [equibiaxial_response(f, [stretch]).force_N[0] for f in (0.5, 1.0, 2.0)]
    assert force[0] < force[1] < force[2], force
    # the ECM and in-plane truss shares do not depend on f (equal facet area): only the body
    # diagonals do, and they are stretched more, the flatter the cell
    parts = [equibiaxial_response(f, [stretch]) for f in (0.5, 1.0, 2.0)]
    assert np.ptp([r.ecm_N[0] + r.collagen_N[0] + r.crosslink_N[0] for r in parts]) < 1e-12
    assert parts[0].body_diagonal_stretch[0] < parts[1].body_diagonal_stretch[0] < parts[2].body_diagonal_stretch[0]


def test_unit_cell_force_is_the_energy_derivative():
    """Thickness held: dE/dlambda = 2 F_x L_IP (the x and y facets carry equal forces)."""
    from cornea_fenicsx.microstructure.truss import truss_energy
    from cornea_fenicsx.constitutive.mooney_rivlin import mr_energy

    mats = Materials()
    cell = make_unit_cell(0.5)
    m = mats.matrix

    def energy(lam):
        x = cell.nodes * np.array([lam, lam, 1.0])
        e = mr_energy(lam, lam, 1.0, m.mu1_MPa, m.mu2_MPa, m.bulk_MPa) * cell.L_ip**2 * cell.L_op
        for kind, law in ((0, mats.collagen), (1, mats.crosslink)):
            s = cell.kind == kind
            e += truss_energy(x[cell.pairs[s, 0]], x[cell.pairs[s, 1]], cell.length[s], cell.area[s], law.energy)
        return e

    lam, h = 1.015, 1e-6
    fd = (energy(lam + h) - energy(lam - h)) / (2 * h)
    assert fd == pytest.approx(2 * equibiaxial_response(0.5, [lam]).force_N[0] * cell.L_ip, rel=1e-6)


def test_unit_cell_with_free_thickness_is_softest_at_f_1():
    """Documented alternative reading (docs/accuracy.md): with sigma_zz = 0 the nearly
    incompressible ECM turns the body diagonals' z-force into lateral stress; their net
    share then goes like (f^2 - 1)^2 and f = 1 is the softest cell."""
    force = [equibiaxial_response(f, [1.02], thickness="free").force_N[0] for f in (0.5, 1.0, 2.0)]
    assert force[1] < force[0] and force[1] < force[2], force


# -- the coupled cornea against the discretisation (Fig. 5) -----------------------------------
def _apex_15(small_model, n_m, n_l):
    model = small_model(kind="coupled", n_meridian=n_m, n_layers=n_l, symmetry="quarter")
    with NewtonSolver(model) as solver:
        ramp([7.5, 15.0], model.set_iop_mmHg, solver)
    return model.apex_displacement_mm()


def _fbar(n_m, n_l):
    grid = build_grid(CorneaGeometry(), MeshParameters(n_m, n_l, "full"))
    return float(shape_factors(grid.nodes, grid.hexes).mean())


def test_mean_shape_factor_falls_with_n_m_and_depends_on_n_m_over_n_l():
    f = [_fbar(n, 3) for n in (14, 20, 26, 32, 38)]
    assert np.all(np.diff(f) < 0), f
    assert _fbar(20, 5) == pytest.approx(_fbar(12, 3), rel=2e-3)
    assert _fbar(28, 7) == pytest.approx(_fbar(12, 3), rel=2e-3)


def test_coupled_cornea_softens_as_n_m_grows_at_three_layers(small_model):
    u = [_apex_15(small_model, n, 3) for n in (10, 14, 18)]
    assert u[0] < u[1] < u[2], u


def test_equal_mean_shape_factor_gives_nearly_the_same_apex_displacement(small_model):
    """(N_L, N_M) = (3, 12) and (5, 20) have the same f-bar (4.175). Tolerance: their apex
    displacements at 15 mmHg differ by < 2 % and by less than a third of the change between
    (3, 10) and (3, 14) (f-bar 5.0 -> 3.6, about the same cell count). Measured: 1.4 % and
    0.24 of it; the pairs converge as N_L grows ((7, 28) is 0.2 % from (5, 20); docs/accuracy.md)."""
    a, b = _apex_15(small_model, 12, 3), _apex_15(small_model, 20, 5)
    spread = abs(_apex_15(small_model, 14, 3) - _apex_15(small_model, 10, 3))
    assert abs(b - a) / a < 0.02, (a, b)
    assert abs(b - a) < spread / 3, (a, b, spread)
