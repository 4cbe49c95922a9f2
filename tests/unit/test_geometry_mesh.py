"""Foundation: biconic geometry (Table 1) and the structured hexahedral mesh (Fig. 2A)."""

import numpy as np
import pytest

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid, corner_scaled_jacobians, shape_factors
from cornea_fenicsx.fem.mesh import mesh_report

GEO = CorneaGeometry()


def test_table1_sag_along_meridians():
    # MODEL.md §1: with p = 1.5 the anterior sag at r = 5.3 is 2.46 (NT) and 2.56 (SI)
    assert GEO.anterior.sag(5.3, 0.0) == pytest.approx(2.46, abs=0.01)
    assert GEO.anterior.sag(0.0, 5.3) == pytest.approx(2.56, abs=0.01)
    assert GEO.apex_elevation_mm() == pytest.approx(2.48, abs=0.1)


def test_sag_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-3.5, 3.5, (2, 50))
    h = 1e-6
    for surface in (GEO.anterior, GEO.posterior):
        gx, gy = surface.sag_gradient(x, y)
        np.testing.assert_allclose(gx, (surface.sag(x + h, y) - surface.sag(x - h, y)) / (2 * h), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(gy, (surface.sag(x, y + h) - surface.sag(x, y - h)) / (2 * h), rtol=1e-6, atol=1e-9)


def test_thickness_along_normal_reaches_posterior_surface():
    x, y = np.array([0.0, 2.0, -4.0]), np.array([0.0, 1.0, 3.0])
    t = GEO.thickness_along_normal(x, y)
    q = np.stack([x, y, GEO.anterior_z(x, y)], 1) - t[:, None] * GEO.anterior_normal(x, y)
    np.testing.assert_allclose(q[:, 2], GEO.posterior_z(q[:, 0], q[:, 1]), atol=1e-12)
    assert t[0] == pytest.approx(0.57, rel=1e-12)


@pytest.mark.parametrize("field, value", [("central_thickness_mm", 0.0), ("anterior_radius_flat_mm", -7.0),
                                          ("diameter_mm", 13.0), ("posterior_asphericity", float("nan"))])
def test_invalid_geometry_names_the_field(field, value):
    with pytest.raises(InputError) as err:
        CorneaGeometry(**{field: value})
    assert err.value.field in (field, "diameter_mm")


@pytest.mark.parametrize("kw", [dict(n_layers=4), dict(n_meridian=1), dict(n_meridian=25, symmetry="half"),
                                dict(symmetry="octant"), dict(n_layers=3.0)])
def test_invalid_mesh_parameters(kw):
    with pytest.raises(InputError):
        MeshParameters(**kw)


def test_fig2a_counts_and_reduced_variants():
    full = build_grid(GEO, MeshParameters(24, 3, "full"))
    assert (len(full.nodes), len(full.hexes)) == (2500, 1728)
    half = build_grid(GEO, MeshParameters(24, 3, "half"))
    assert (len(half.nodes), len(half.hexes)) == (13 * 25 * 4, 12 * 24 * 3)
    quarter = build_grid(GEO, MeshParameters(24, 3, "quarter"))
    assert (len(quarter.nodes), len(quarter.hexes)) == (13 * 13 * 4, 12 * 12 * 3)
    assert np.all(half.nodes[:, 0] >= 0) and np.all(quarter.nodes[:, :2] >= 0)
    assert len(half.facets["symmetry_x"]) == 24 * 3 and len(quarter.facets["symmetry_y"]) == 12 * 3


def test_mesh_reproduces_table1():
    grid = build_grid(GEO, MeshParameters(24, 3, "full"))
    rep = mesh_report(grid, GEO)
    assert rep["apex_elevation_mm"] == pytest.approx(2.48, abs=0.10)
    assert rep["central_thickness_mm"] == pytest.approx(0.57, rel=0.01)
    assert rep["diameter_mm"] == pytest.approx(10.6, rel=1e-9)
    r = np.hypot(*grid.nodes[(grid.node_ijs[:, 2] == 3) & (grid.node_ijs[:, 0] == 0)][:, :2].T)
    np.testing.assert_allclose(r, 5.3, rtol=1e-12)


@pytest.mark.parametrize("n_m, n_l", [(24, 3), (40, 5), (12, 1)])
def test_every_corner_jacobian_is_positive(n_m, n_l):
    grid = build_grid(GEO, MeshParameters(n_m, n_l, "full"))
    sj = corner_scaled_jacobians(grid.nodes, grid.hexes)
    assert sj.min() > 0
    assert mesh_report(grid, GEO)["min_scaled_jacobian"] == pytest.approx(sj.min())


def _edge_vectors(grid, axis):
    """Anterior-surface grid edges along grid axis 0 (i) or 1 (j): start points and unit vectors."""
    n, nl = grid.params.n_meridian, grid.params.n_layers
    top = grid.node_ijs[:, 2] == nl
    idx = np.full((n + 1, n + 1), -1)
    idx[grid.node_ijs[top, 0], grid.node_ijs[top, 1]] = np.nonzero(top)[0]
    a, b = (idx[:-1, :], idx[1:, :]) if axis == 0 else (idx[:, :-1], idx[:, 1:])
    xa, xb = grid.nodes[a.ravel(), :2], grid.nodes[b.ravel(), :2]
    d = xb - xa
    return 0.5 * (xa + xb), d / np.linalg.norm(d, axis=1, keepdims=True), a.ravel(), b.ravel()


def test_grid_lines_follow_nt_si_at_centre_and_limbus_at_rim():
    grid = build_grid(GEO, MeshParameters(26, 3, "full"))
    n = 26
    for axis, ref in ((0, np.array([1.0, 0.0])), (1, np.array([0.0, 1.0]))):
        mid, unit, a, b = _edge_vectors(grid, axis)
        central = np.hypot(*mid.T) < 1.5
        angle = np.degrees(np.arccos(np.clip(np.abs(unit[central] @ ref), 0, 1)))
        assert central.sum() > 10 and angle.max() < 5.0
        # edges along the rim (both nodes on the limbus ring) are tangent to the limbus circle
        ij = grid.node_ijs
        on_rim = lambda k: (ij[k, 1 - axis] == 0) | (ij[k, 1 - axis] == n)
        rim = on_rim(a) & on_rim(b)
        radial = mid[rim] / np.linalg.norm(mid[rim], axis=1, keepdims=True)
        tangent_error = np.degrees(np.arcsin(np.clip(np.abs(np.sum(unit[rim] * radial, 1)), 0, 1)))
        assert rim.sum() == 2 * n and tangent_error.max() < 10.0


def test_the_grid_quality_numbers_by_chunks_are_those_of_every_cell_at_once(monkeypatch):
    from cornea_fenicsx.geometry import grid as grid_module
    from cornea_fenicsx.geometry.grid import mean_shape_factor, min_scaled_jacobian

    g = build_grid(CorneaGeometry(), MeshParameters(40, 3, "quarter"))
    bent = g.nodes.copy()
    bent[g.hexes[-1, 6]] = bent[g.hexes[-1, 0]]  # the last cell's corner folded: its Jacobian the least
    monkeypatch.setattr(grid_module, "_QUALITY_CHUNK", 37)  # chunks that do not divide the cells
    assert min_scaled_jacobian(bent, g.hexes) == corner_scaled_jacobians(bent, g.hexes).min() < 0.5
    assert np.isclose(mean_shape_factor(g.nodes, g.hexes), shape_factors(g.nodes, g.hexes).mean(), rtol=1e-14)
    bent[g.hexes[5, 2]] = np.nan
    with np.errstate(invalid="ignore"):
        assert np.isnan(min_scaled_jacobian(bent, g.hexes))  # a NaN cell is not hidden by the chunks
