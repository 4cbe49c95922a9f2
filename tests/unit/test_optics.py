"""Clinical optics (power maps, Sim-K, Kmax) and pachymetry of point-cloud surfaces."""

import numpy as np
import pytest

from cornea_fenicsx.analysis import optics
from cornea_fenicsx.results.plots import plot_power_map
from cornea_fenicsx.errors import InputError
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid
from cornea_fenicsx.results.plots import plot_thickness_map
from cornea_fenicsx.analysis.pachymetry import thickness_map

GEO = CorneaGeometry()
GRID = build_grid(GEO, MeshParameters(26, 3, "full"))


def sphere_points(radius_mm, r_max=5.3, n=41):
    t = np.linspace(-r_max, r_max, n)
    x, y = (a.ravel() for a in np.meshgrid(t, t))
    keep = np.hypot(x, y) <= r_max
    x, y = x[keep], y[keep]
    return np.stack([x, y, -(radius_mm - np.sqrt(radius_mm**2 - x**2 - y**2))], axis=1)


def conic_axial_power(radius_mm, p, r):
    """Axial power of a conic meridian r² = 2Rz − p z² at height r: 337.5 / √(R² + (1 − p) r²)."""
    return 337.5 / np.sqrt(radius_mm**2 + (1 - p) * r**2)


@pytest.mark.parametrize("kind", optics.POWER_KINDS)
def test_sphere_has_uniform_power(kind):
    radius = 7.8
    surface = optics.fit_anterior_surface(sphere_points(radius))
    m = optics.power_map(surface, kind)
    assert np.count_nonzero(np.isfinite(m.power_D)) > 15000
    assert np.nanmax(np.abs(m.power_D - 337.5 / radius)) < 0.01


def test_keratometric_power_is_337_5_over_radius():
    assert optics.keratometric_power_D(1 / 7.5) == pytest.approx(45.0)


@pytest.mark.parametrize("symmetry", ["full", "half", "quarter"])
def test_table1_sim_k(symmetry):
    # The biconic is fitted exactly, so the only tolerance is round-off: 0.01 D. Along a
    # principal meridian the biconic is a conic, whose axial power on the 3 mm ring is
    # 337.5/√(R² + (1 − p) r²): with p = 1.5 it is 0.45 D above the apical 337.5/R.
    # SI (R = 7.41 mm) is the optically steep meridian: more power (MODEL.md's "steep NT"
    # names the larger radius).
    grid = GRID if symmetry == "full" else build_grid(GEO, MeshParameters(26, 3, symmetry))
    result = optics.analyse_anterior(optics.anterior_points(grid), symmetry=symmetry)
    k = result.sim_k
    assert k.flat_D == pytest.approx(conic_axial_power(7.56, 1.5, 1.5), abs=0.01)
    assert k.steep_D == pytest.approx(conic_axial_power(7.41, 1.5, 1.5), abs=0.01)
    assert (k.flat_axis_deg, k.steep_axis_deg) == (0.0, 90.0)
    assert k.astigmatism_D == pytest.approx(k.steep_D - k.flat_D)
    assert k.astigmatism_D == pytest.approx(0.93, abs=0.01)
    a = result.apical  # apical principal powers: Table 1's radii themselves
    assert a.flat_D == pytest.approx(337.5 / 7.56, abs=0.01)
    assert a.steep_D == pytest.approx(337.5 / 7.41, abs=0.01)
    assert a.steep_axis_deg == pytest.approx(90.0, abs=1e-6)
    assert abs(k.steep_D - a.steep_D) < 0.6  # the asphericity shift, documented above


def _bump(x, y):
    return 0.030 * np.exp(-(x**2 + (y + 1.0) ** 2) / 2.0)  # 30 µm, σ = 1 mm, at (0, −1)


def test_kmax_locates_a_local_steepening():
    # base: Table 1 radii with a normal prolate asphericity p = 0.8 (Q = −0.2). Table 1's
    # p = 1.5 is oblate: its tangential power rises to 57.7 D at r = 4 mm, above the bump's.
    geo = CorneaGeometry(anterior_asphericity=0.8)
    pts = optics.anterior_points(build_grid(geo, MeshParameters(26, 3, "full"))).copy()
    base = optics.kmax(optics.fit_anterior_surface(pts))
    pts[:, 2] += _bump(pts[:, 0], pts[:, 1])
    surface = optics.fit_anterior_surface(pts)
    k = optics.kmax(surface)
    assert np.hypot(k.x_mm, k.y_mm + 1.0) < 0.5
    assert k.power_D > base.power_D + 4.0
    # apex-centred axial map stays finite; its maximum lies on the bump's meridian, smeared outward
    ka = optics.kmax(surface, kind="axial")
    assert abs(ka.x_mm) < 0.1 and -2.0 < ka.y_mm < -0.5 and ka.power_D < k.power_D


def test_axial_map_about_a_tilted_axis_diverges_but_apex_centring_does_not():
    pts = optics.anterior_points(GRID).copy()
    pts[:, 2] += _bump(pts[:, 0], pts[:, 1])
    surface = optics.fit_anterior_surface(pts)
    x0, y0 = optics.apex_mm(surface)
    assert abs(x0) < 1e-9 and -0.3 < y0 < -0.05  # the apex moves towards the bump
    near = 0.02
    off_axis = optics.power_D(surface, 0.0, -near, "axial", centre=(0.0, 0.0))
    centred = optics.power_D(surface, x0, y0 - near, "axial")
    assert abs(off_axis) > 100 and 40 < centred < 60


def test_power_map_png(tmp_path):
    surface = optics.fit_anterior_surface(optics.anterior_points(GRID))
    m = optics.power_map(surface, "tangential", diameter_mm=8.0, n_samples=81)
    path = tmp_path / "tangential.png"
    k = optics.kmax(surface)
    plot_power_map(path, m, "tangential power", marker=(k.x_mm, k.y_mm))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("call, field", [
    (lambda s: optics.power_map(s, "sagittal"), "kind"),
    (lambda s: optics.sim_k(s, zone_diameter_mm=20.0), "zone_diameter_mm"),
    (lambda s: optics.sim_k(s, n_meridians=7), "n_meridians"),
    (lambda s: optics.kmax(s, zone_diameter_mm=-1.0), "zone_diameter_mm"),
    (lambda s: optics.power_D(s, 0.0, 1.0, centre="pupil"), "centre"),
])
def test_invalid_optics_arguments(call, field):
    surface = optics.fit_anterior_surface(optics.anterior_points(GRID))
    with pytest.raises(InputError) as err:
        call(surface)
    assert err.value.field == field


@pytest.mark.parametrize("points, kw, field", [
    (np.zeros((10, 2)), {}, "points_mm"),
    (sphere_points(7.8), {"symmetry": "half"}, "symmetry"),
    (sphere_points(7.8), {"symmetry": "octant"}, "symmetry"),
    (sphere_points(7.8)[:50], {}, "points_mm"),
    (sphere_points(7.8), {"zernike_order": 30}, "zernike_order"),
])
def test_invalid_point_clouds(points, kw, field):
    with pytest.raises(InputError) as err:
        optics.fit_anterior_surface(points, **kw)
    assert err.value.field == field


# ----------------------------------------------------------------------------- pachymetry

def test_reference_grid_is_thinnest_at_the_centre():
    pach = thickness_map(GRID)
    assert pach.thickness_mm.shape == (27, 27)
    centre = pach.thinnest(zone_diameter_mm=9.0)
    assert (centre.thickness_mm, centre.x_mm, centre.y_mm) == (pytest.approx(0.57, abs=1e-12), 0.0, 0.0)
    assert pach.central_thickness_mm(26) == pytest.approx(0.57, abs=1e-12)
    # over the whole map Table 1's cornea is thinnest at the NT limbus (oblate anterior, p = 1.5)
    rim = pach.thinnest()
    assert rim.thickness_mm == pytest.approx(0.539, abs=1e-3)
    assert abs(rim.x_mm) == pytest.approx(5.3) and rim.y_mm == pytest.approx(0.0, abs=1e-12)
    # the column length is the normal thickness of the reference geometry
    np.testing.assert_allclose(pach.thickness_mm, GEO.thickness_along_normal(pach.x_mm, pach.y_mm), atol=1e-12)


@pytest.mark.parametrize("symmetry", ["full", "half"])
def test_synthetic_thinning_moves_the_thinnest_point(symmetry, tmp_path):
    grid = build_grid(GEO, MeshParameters(26, 3, symmetry))
    pos = grid.nodes.copy()
    post = grid.node_ijs[:, 2] == 0
    x, y = pos[post, 0], pos[post, 1]
    pos[post, 2] += 0.08 * np.exp(-(x**2 + (y + 1.0) ** 2) / (2 * 0.5**2))  # posterior moves forward
    pach = thickness_map(grid, pos)
    thin = pach.thinnest()
    assert np.hypot(thin.x_mm, thin.y_mm + 1.0) < 0.3  # half the grid spacing (0.41 mm) and a margin
    assert thin.thickness_mm < 0.57 - 0.05
    assert pach.thinnest(9.0) == thin
    path = tmp_path / "pachymetry.png"
    plot_thickness_map(path, pach, "pachymetry", zone_diameter_mm=9.0)
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_pachymetry_rejects_wrong_input():
    with pytest.raises(InputError) as err:
        thickness_map(GRID, GRID.nodes[:-1])
    assert err.value.field == "positions_mm"
    with pytest.raises(InputError) as err:
        thickness_map(GRID).thinnest(zone_diameter_mm=0.0)
    assert err.value.field == "zone_diameter_mm"
