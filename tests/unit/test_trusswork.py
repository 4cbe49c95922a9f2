"""The trusswork (MODEL.md §3): counts, lamina directions, areas with the symmetry-plane halving
rule, and the truss forces of unit cells under homogeneous equibiaxial stretch. Pure numpy."""

import numpy as np
import pytest

from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, StructuredGrid, build_grid
from cornea_fenicsx.constitutive.collagen import Collagen
from cornea_fenicsx.constitutive.crosslink import Crosslink
from cornea_fenicsx.microstructure.trusswork import CELL_PAIRS, COLLAGEN, CROSSLINK, cell_truss_kinds, build_trusswork
from cornea_fenicsx.microstructure.truss import truss_forces_and_tangents


def _grid(n_m, n_l, symmetry="full"):
    return build_grid(CorneaGeometry(), MeshParameters(n_m, n_l, symmetry))


def _classify(grid, tw):
    """Per truss: grid-index offsets (di, dj, ds) from node a to node b and a class name."""
    ijs = grid.node_ijs
    d = np.abs(ijs[tw.nodes[:, 1]] - ijs[tw.nodes[:, 0]])
    di, dj, ds = d.T
    cls = np.full(len(d), "other", dtype=object)
    cls[(di == 1) & (dj == 0) & (ds == 0)] = "edge_i"
    cls[(di == 0) & (dj == 1) & (ds == 0)] = "edge_j"
    cls[(di == 1) & (dj == 1) & (ds == 0)] = "face_diagonal"
    cls[(di == 1) & (dj == 1) & (ds == 1)] = "body_diagonal"
    return cls


# -- counts and lamina directions -------------------------------------------------------------

def test_counts_of_fig2_mesh():
    """N_M = 24, N_L = 3, full disk: MODEL.md §3's count check."""
    grid = _grid(24, 3)
    tw = build_trusswork(grid)
    assert tw.counts == {"total": 16320, "collagen": 2400, "crosslink": 13920}
    cls = _classify(grid, tw)
    assert not np.any(cls == "other"), "a truss joins nodes that are not edge/diagonal neighbours"
    s_a = grid.node_ijs[tw.nodes[:, 0], 2]
    s_b = grid.node_ijs[tw.nodes[:, 1], 2]
    for s in range(4):
        on = (s_a == s) & (s_b == s)
        assert np.count_nonzero(on & (cls == "edge_i")) == 600
        assert np.count_nonzero(on & (cls == "edge_j")) == 600
        assert np.count_nonzero(on & (cls == "face_diagonal")) == 1152
        assert np.count_nonzero(on) == 2352
    assert np.count_nonzero(cls == "body_diagonal") == 6912
    assert np.all(np.abs(s_b - s_a)[cls == "body_diagonal"] == 1)
    # deduplicated: no node pair twice
    key = np.sort(tw.nodes, axis=1)
    assert len(np.unique(key, axis=0)) == len(key)


@pytest.mark.parametrize("n_m,n_l", [(24, 3), (7, 1), (6, 5)])
def test_lamina_directions(n_m, n_l):
    """Surface s carries collagen along i when s is even and along j when s is odd — every such
    edge and nothing else; laminae of both directions are equally many."""
    grid = _grid(n_m, n_l)
    tw = build_trusswork(grid)
    cls = _classify(grid, tw)
    s_a = grid.node_ijs[tw.nodes[:, 0], 2]
    s_b = grid.node_ijs[tw.nodes[:, 1], 2]
    collagen = tw.kind == COLLAGEN
    assert np.all(s_a[collagen] == s_b[collagen]), "collagen must lie in a surface"
    direction = {}
    for s in range(n_l + 1):
        on = (s_a == s) & (s_b == s)
        along = "edge_i" if s % 2 == 0 else "edge_j"
        across = "edge_j" if s % 2 == 0 else "edge_i"
        np.testing.assert_array_equal(collagen[on], cls[on] == along)
        assert np.count_nonzero(collagen[on]) == n_m * (n_m + 1)
        assert np.all(tw.kind[on & (cls == across)] == CROSSLINK)
        direction[s] = along
    assert np.all(tw.kind[cls == "face_diagonal"] == CROSSLINK)
    assert np.all(tw.kind[cls == "body_diagonal"] == CROSSLINK)
    values = list(direction.values())
    assert values.count("edge_i") == values.count("edge_j") == (n_l + 1) // 2
    # geometrically: at the centre the i lamina runs along x (NT), the j lamina along y (SI)
    centre = (2 * grid.node_ijs[tw.nodes[:, 0], 0] == n_m) | (2 * grid.node_ijs[tw.nodes[:, 0], 1] == n_m)
    d = grid.nodes[tw.nodes[:, 1]] - grid.nodes[tw.nodes[:, 0]]
    sel = collagen & centre
    along_x = np.abs(d[sel, 0]) > np.abs(d[sel, 1])
    np.testing.assert_array_equal(along_x, s_a[sel] % 2 == 0)


def test_each_cell_owns_its_trusses():
    """Every truss joins two nodes of its owner cell, and the 16 trusses of any cell are trusses."""
    grid = _grid(8, 3)
    tw = build_trusswork(grid)
    cell_nodes = grid.hexes[tw.owner_cell]
    for end in (0, 1):
        assert np.all(np.any(cell_nodes == tw.nodes[:, end, None], axis=1))
    keys = set(map(tuple, np.sort(tw.nodes, axis=1)))
    pairs = np.sort(grid.hexes[:, CELL_PAIRS], axis=2).reshape(-1, 2)
    assert set(map(tuple, pairs)) == keys


# -- areas --------------------------------------------------------------------------------------

@pytest.mark.parametrize("n_m,n_l", [(24, 3), (6, 5), (4, 1)])
def test_areas_full(n_m, n_l):
    grid = _grid(n_m, n_l)
    tw = build_trusswork(grid)
    s = grid.node_ijs[:, 2]
    sa, sb = s[tw.nodes[:, 0]], s[tw.nodes[:, 1]]
    surface = ((sa == 0) & (sb == 0)) | ((sa == n_l) & (sb == n_l))
    np.testing.assert_allclose(tw.area_mm2[surface], 1.0 / (2 * n_m * n_l), rtol=1e-15)
    np.testing.assert_allclose(tw.area_mm2[~surface], 1.0 / (n_m * n_l), rtol=1e-15)
    assert np.count_nonzero(surface) == 2 * (2 * n_m * (n_m + 1) + 2 * n_m * n_m)
    np.testing.assert_allclose(
        tw.length_mm, np.linalg.norm(grid.nodes[tw.nodes[:, 1]] - grid.nodes[tw.nodes[:, 0]], axis=1))


@pytest.mark.parametrize("symmetry,planes,factor", [("half", (0,), 2), ("quarter", (0, 1), 4)])
@pytest.mark.parametrize("n_m,n_l", [(12, 3), (6, 1)])
def test_symmetry_plane_halving(symmetry, planes, factor, n_m, n_l):
    """Trusses in a symmetry plane carry half their area, so the reduced model's Σ A L (and
    Σ A, Σ A L² per kind) times 2 (half) or 4 (quarter) is the full model's."""
    full_grid, red_grid = _grid(n_m, n_l), _grid(n_m, n_l, symmetry)
    full, red = build_trusswork(full_grid), build_trusswork(red_grid)
    # the reduced trusswork is the full one restricted to the reduced index range
    ijs = full_grid.node_ijs
    inside = np.all([np.all(2 * ijs[full.nodes, ax] >= n_m, axis=1) for ax in planes], axis=0)
    assert red.counts["total"] == np.count_nonzero(inside)
    # halving: exactly the trusses with both nodes in a plane
    rij = red_grid.node_ijs
    in_plane = np.zeros(len(red.kind), dtype=bool)
    for ax in planes:
        in_plane |= np.all(2 * rij[red.nodes, ax] == n_m, axis=1)
    assert np.any(in_plane)
    s = rij[:, 2]
    sa, sb = s[red.nodes[:, 0]], s[red.nodes[:, 1]]
    surface = ((sa == 0) & (sb == 0)) | ((sa == n_l) & (sb == n_l))
    expected = np.where(surface, 0.5, 1.0) / (n_m * n_l) * np.where(in_plane, 0.5, 1.0)
    np.testing.assert_allclose(red.area_mm2, expected, rtol=1e-15)
    # the sums
    for kind in (COLLAGEN, CROSSLINK):
        f, r = full.kind == kind, red.kind == kind
        for p in (0, 1, 2):
            total_full = np.sum(full.area_mm2[f] * full.length_mm[f] ** p)
            total_red = factor * np.sum(red.area_mm2[r] * red.length_mm[r] ** p)
            np.testing.assert_allclose(total_red, total_full, rtol=1e-12)


# -- unit cells under equibiaxial stretch ---------------------------------------------------

def _box_stack(a, h, n_l):
    """A column of n_l cubes-ish cells (a × a × h) as a StructuredGrid with grid indices."""
    ijs = np.array([(i, j, s) for s in range(n_l + 1) for j in (0, 1) for i in (0, 1)])
    nodes = np.column_stack([a * ijs[:, 0], a * ijs[:, 1], h * ijs[:, 2]]).astype(float)

    def node(i, j, s):
        return i + 2 * (j + 2 * s)

    hexes = np.array([[node(0, 0, k), node(1, 0, k), node(1, 1, k), node(0, 1, k),
                       node(0, 0, k + 1), node(1, 0, k + 1), node(1, 1, k + 1), node(0, 1, k + 1)]
                      for k in range(n_l)])
    cell_ijk = np.array([(0, 0, k + 1) for k in range(n_l)])
    # n_meridian = 2 only sets w_M = 1/2 here; the cell geometry is the box
    return StructuredGrid(MeshParameters(2, n_l, "full"), nodes, ijs, hexes, cell_ijk, {})


def test_cell_kinds_odd_and_even():
    """Odd cell: bottom i-edges collagen, top j-edges collagen; even cell: mirrored."""
    grid = _box_stack(1.0, 0.2, 3)
    kinds = cell_truss_kinds(grid)
    C, X = COLLAGEN, CROSSLINK
    # CELL_PAIRS order: EDGES_I (bottom, bottom, top, top), EDGES_J (same), 4 face diag, 4 body
    odd = [C, C, X, X, X, X, C, C] + [X] * 8
    even = [X, X, C, C, C, C, X, X] + [X] * 8
    np.testing.assert_array_equal(kinds[0], odd)
    np.testing.assert_array_equal(kinds[1], even)
    np.testing.assert_array_equal(kinds[2], odd)


@pytest.mark.parametrize("n_l", [1, 3])
@pytest.mark.parametrize("lam", [1.03, 0.985, 1.0])
def test_unit_cell_equibiaxial_forces(n_l, lam):
    """A box a × a × h (one cell, or a column of 3) stretched by λ in x and y, 1 in z: edges and
    face diagonals stretch λ, body diagonals sqrt((2a²λ² + h²)/(2a² + h²)); every truss force is
    P(λ) A with A from the weight rule, along the deformed truss."""
    a, h = 0.4, 0.19
    grid = _box_stack(a, h, n_l)
    tw = build_trusswork(grid)
    n_surf = 6 * (n_l + 1)
    assert tw.counts == {"total": n_surf + 4 * n_l, "collagen": 2 * (n_l + 1),
                         "crosslink": 4 * (n_l + 1) + 4 * n_l}
    laws = {COLLAGEN: Collagen(), CROSSLINK: Crosslink()}
    F = np.diag([lam, lam, 1.0])
    x = grid.nodes @ F.T
    xa, xb = x[tw.nodes[:, 0]], x[tw.nodes[:, 1]]

    cls = _classify(grid, tw)
    lam_body = np.sqrt((2 * a**2 * lam**2 + h**2) / (2 * a**2 + h**2))
    lam_expected = np.where(cls == "body_diagonal", lam_body, lam)
    s = grid.node_ijs[:, 2]
    sa, sb = s[tw.nodes[:, 0]], s[tw.nodes[:, 1]]
    surface = ((sa == 0) & (sb == 0)) | ((sa == n_l) & (sb == n_l))
    area = np.where(surface, 1.0 / (2 * 2 * n_l), 1.0 / (2 * n_l))
    np.testing.assert_allclose(tw.area_mm2, area, rtol=1e-15)

    for kind, law in laws.items():
        m = tw.kind == kind
        r = truss_forces_and_tangents(xa[m], xb[m], tw.length_mm[m], tw.area_mm2[m],
                                      law.stress, law.stiffness)
        np.testing.assert_allclose(r.stretch, lam_expected[m], rtol=1e-14)
        force = law.stress(lam_expected[m]) * area[m]
        np.testing.assert_allclose(r.force, force, rtol=1e-12, atol=1e-18)
        direction = (xb[m] - xa[m]) / np.linalg.norm(xb[m] - xa[m], axis=1)[:, None]
        np.testing.assert_allclose(r.T_b, force[:, None] * direction, rtol=1e-12, atol=1e-18)
        # tangent along the truss axis: n·K_bb·n = 𝒜 A / L
        nKn = np.einsum("ti,tij,tj->t", direction, r.K[:, 3:, 3:], direction)
        np.testing.assert_allclose(nKn, law.stiffness(lam_expected[m]) * area[m] / tw.length_mm[m],
                                   rtol=1e-12)
    # collagen only in edges, every in-plane edge under the same λ: per lamina 2 fibres
    assert np.all(np.isin(cls[tw.kind == COLLAGEN], ["edge_i", "edge_j"]))
    if lam == 1.0:  # the reference state is stress free
        r = truss_forces_and_tangents(xa, xb, tw.length_mm, tw.area_mm2, Crosslink().stress,
                                      want_tangent=False)
        assert np.all(r.force == 0.0)
