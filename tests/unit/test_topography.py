"""Patient geometry from elevation maps: Zernike basis, biconic + Zernike fits, CSV input."""

import math
from dataclasses import replace

import numpy as np
import pytest

from cornea_fenicsx.geometry import topography
from cornea_fenicsx.errors import InputError
from cornea_fenicsx.geometry.biconic import Biconic, CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid, corner_scaled_jacobians
from cornea_fenicsx.fem.mesh import cache_key

ANTERIOR, POSTERIOR, THICKNESS = Biconic(7.8, 7.6, 0.8), Biconic(6.6, 6.3, 0.9), 0.55
R_DATA, R_POSTERIOR = 5.3, 4.5  # posterior measured over a smaller zone, blank outside


def elevation_rows(noise_mm=0.0, seed=0):
    t = np.arange(-5.25, 5.2501, 0.25)
    x, y = (a.ravel() for a in np.meshgrid(t, t))
    keep = np.hypot(x, y) <= R_DATA
    x, y = x[keep], y[keep]
    rng = np.random.default_rng(seed)
    ant = -ANTERIOR.sag(x, y) + rng.normal(0, noise_mm, len(x)) * (noise_mm > 0)
    post = -THICKNESS - POSTERIOR.sag(x, y) + rng.normal(0, noise_mm, len(x)) * (noise_mm > 0)
    post = np.where(np.hypot(x, y) <= R_POSTERIOR, post, np.nan)
    return x, y, ant, post


def write_csv(path, x, y, ant, post, header="x,y,anterior_z,posterior_z"):
    lines = [header] + [f"{a:.17g},{b:.17g},{c:.17g},{'' if math.isnan(d) else f'{d:.17g}'}"
                        for a, b, c, d in zip(x, y, ant, post)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def exact_fit(tmp_path):
    return topography.fit_elevation_csv(write_csv(tmp_path / "exact.csv", *elevation_rows()), 8)


# ----------------------------------------------------------------------------- Zernike basis

def test_zernike_terms_match_their_closed_forms():
    rng = np.random.default_rng(1)
    r, t = np.sqrt(rng.uniform(0, 1, 200)), rng.uniform(0, 2 * np.pi, 200)
    z = topography.zernike_design(r * np.cos(t), r * np.sin(t), 4)
    idx = topography.zernike_indices(4)
    assert len(idx) == 15 and idx[4] == (2, 0)  # ANSI order
    expected = {(0, 0): np.ones_like(r), (2, 0): math.sqrt(3) * (2 * r**2 - 1),
                (2, -2): math.sqrt(6) * r**2 * np.sin(2 * t), (3, 1): math.sqrt(8) * (3 * r**3 - 2 * r) * np.cos(t),
                (4, 0): math.sqrt(5) * (6 * r**4 - 6 * r**2 + 1), (4, 4): math.sqrt(10) * r**4 * np.cos(4 * t)}
    for nm, values in expected.items():
        np.testing.assert_allclose(z[:, idx.index(nm)], values, atol=1e-12)


def test_zernike_terms_are_orthonormal_on_the_disk():
    # Gauss–Legendre in r (weight r) and uniform θ: exact for these polynomial products
    gr, gw = np.polynomial.legendre.leggauss(20)
    r, wr = 0.5 * (gr + 1), 0.5 * gw
    t = 2 * np.pi * np.arange(64) / 64
    rr, tt = (a.ravel() for a in np.meshgrid(r, t))
    weight = (np.tile(wr, 64) * rr) * (2 * np.pi / 64) / np.pi  # mean over the unit disk
    z = topography.zernike_design(rr * np.cos(tt), rr * np.sin(tt), 8)
    np.testing.assert_allclose((z * weight[:, None]).T @ z, np.eye(z.shape[1]), atol=1e-10)


# ----------------------------------------------------------------------------- fits

def test_exact_biconic_map_is_fitted_back(exact_fit):
    for surface, biconic, apex in ((exact_fit.anterior, ANTERIOR, 0.0), (exact_fit.posterior, POSTERIOR, -THICKNESS)):
        assert surface.radius_x_mm == pytest.approx(biconic.radius_x_mm, abs=1e-4)
        assert surface.radius_y_mm == pytest.approx(biconic.radius_y_mm, abs=1e-4)
        assert surface.asphericity == pytest.approx(biconic.asphericity, abs=1e-3)
        assert surface.apex_z_mm == pytest.approx(apex, abs=1e-9)
        assert surface.rms_mm < 1e-6
    assert exact_fit.posterior.normalisation_radius_mm <= R_POSTERIOR
    assert exact_fit.central_thickness_mm == pytest.approx(THICKNESS, abs=1e-9)


def test_noisy_map_leaves_the_noise_as_residual(tmp_path):
    sigma = 0.002
    fit = topography.fit_elevation_csv(write_csv(tmp_path / "noisy.csv", *elevation_rows(sigma, seed=3)), 8)
    for surface in (fit.anterior, fit.posterior):
        assert surface.rms_mm == pytest.approx(sigma, rel=0.2)
        assert surface.radius_x_mm == pytest.approx(7.8 if surface is fit.anterior else 6.6, abs=0.05)
    grid = build_grid(fit, MeshParameters(16, 3, "full"))
    assert corner_scaled_jacobians(grid.nodes, grid.hexes).min() > 0


def test_fitted_derivatives_match_finite_differences(tmp_path):
    fit = topography.fit_elevation_csv(write_csv(tmp_path / "noisy.csv", *elevation_rows(0.002)), 8)
    s = fit.anterior
    assert max(abs(c) for c in s.zernike_coefficients_mm) > 1e-5  # the Zernike part is exercised
    rng = np.random.default_rng(2)
    x, y = rng.uniform(-3.5, 3.5, (2, 40))
    h = 1e-5
    gx, gy = s.gradient(x, y)
    np.testing.assert_allclose(gx, (s.z(x + h, y) - s.z(x - h, y)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(gy, (s.z(x, y + h) - s.z(x, y - h)) / (2 * h), atol=1e-8)
    hxx, hxy, hyy = s.hessian(x, y)
    np.testing.assert_allclose(hxx, (s.gradient(x + h, y)[0] - s.gradient(x - h, y)[0]) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(hxy, (s.gradient(x, y + h)[0] - s.gradient(x, y - h)[0]) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(hyy, (s.gradient(x, y + h)[1] - s.gradient(x, y - h)[1]) / (2 * h), atol=1e-6)


def test_fitted_geometry_drives_the_mesher(exact_fit):
    params = MeshParameters(26, 3, "full")
    grid = build_grid(exact_fit, params)
    assert corner_scaled_jacobians(grid.nodes, grid.hexes).min() > 0
    # same grid as the equivalent biconic CorneaGeometry: the interface is the same
    geo = CorneaGeometry(central_thickness_mm=THICKNESS, diameter_mm=exact_fit.diameter_mm,
                         anterior_radius_steep_mm=7.8, anterior_radius_flat_mm=7.6, anterior_asphericity=0.8,
                         posterior_radius_steep_mm=6.6, posterior_radius_flat_mm=6.3, posterior_asphericity=0.9)
    np.testing.assert_allclose(grid.nodes, build_grid(geo, params).nodes, atol=1e-9)
    assert exact_fit.apex_elevation_mm() == pytest.approx(geo.apex_elevation_mm(), abs=1e-9)
    assert cache_key(exact_fit, params).startswith("cornea-M26-L3-full-")
    quarter = build_grid(exact_fit, MeshParameters(12, 1, "quarter"))
    assert corner_scaled_jacobians(quarter.nodes, quarter.hexes).min() > 0


def test_smaller_limbus_diameter(tmp_path):
    fit = topography.fit_elevation_csv(write_csv(tmp_path / "e.csv", *elevation_rows()), 6, diameter_mm=10.0)
    assert fit.limbus_radius_mm == 5.0


# ----------------------------------------------------------------------------- invalid input

def _rows_with(column, index, value):
    x, y, ant, post = (np.asarray(a, dtype=object) for a in elevation_rows())
    {"x": x, "y": y, "anterior_z": ant, "posterior_z": post}[column][index] = value
    return x, y, ant, post


def _write_raw(path, x, y, ant, post, header="x,y,anterior_z,posterior_z"):
    def cell(v):
        return "" if isinstance(v, float) and math.isnan(v) else str(v)
    rows = [header] + [",".join(cell(v) for v in row) for row in zip(x, y, ant, post)]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("make, field", [
    (lambda p: _write_raw(p, *elevation_rows(), header="x,y,anterior_z,back_z"), "posterior_z"),
    (lambda p: _write_raw(p, *elevation_rows(), header="x,anterior_z,posterior_z,y_"), "y"),
    (lambda p: _write_raw(p, *_rows_with("x", 7, "abc")), "x"),
    (lambda p: _write_raw(p, *_rows_with("anterior_z", 3, "nan")), "anterior_z"),
    (lambda p: _write_raw(p, *_rows_with("anterior_z", 3, float("nan"))), "anterior_z"),
    (lambda p: _write_raw(p, *_rows_with("posterior_z", 0, "1e400")), "posterior_z"),
    (lambda p: _write_raw(p, *(np.asarray(a)[:40] for a in elevation_rows())), "anterior_z"),
    (lambda p: _write_raw(p, *elevation_rows()[:3], np.full(len(elevation_rows()[0]), np.nan)), "posterior_z"),
    (lambda p: _write_raw(p, *[a if k != 2 else -a for k, a in enumerate(elevation_rows())]), "anterior_z"),
    (lambda p: (p.write_text(""), p)[1], "elevation_csv"),
    (lambda p: p.with_name("missing.csv"), "elevation_csv"),
])
def test_invalid_csv_names_the_column(tmp_path, make, field):
    path = make(tmp_path / "bad.csv")
    with pytest.raises(InputError) as err:
        topography.fit_elevation_csv(path, 8)
    assert err.value.field == field


@pytest.mark.parametrize("kw, field", [
    ({"zernike_order": -1}, "zernike_order"), ({"zernike_order": 2.0}, "zernike_order"),
    ({"zernike_order": 21}, "zernike_order"), ({"diameter_mm": 12.0}, "diameter_mm"),
    ({"diameter_mm": 0.0}, "diameter_mm"),
])
def test_invalid_fit_arguments(tmp_path, kw, field):
    path = write_csv(tmp_path / "e.csv", *elevation_rows())
    with pytest.raises(InputError) as err:
        topography.fit_elevation_csv(path, **{"zernike_order": 8} | kw)
    assert err.value.field == field


def test_posterior_in_front_of_anterior_is_rejected(exact_fit):
    with pytest.raises(InputError) as err:
        replace(exact_fit, posterior=replace(exact_fit.posterior, apex_z_mm=0.1))
    assert err.value.field == "posterior_z"
