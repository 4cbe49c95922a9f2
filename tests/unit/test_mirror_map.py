"""Reflection of a reduced grid onto the whole cornea (results/mirror.py), pure numpy."""

import numpy as np
import pytest

from cornea_fenicsx.geometry import CorneaGeometry, MeshParameters, build_grid
from cornea_fenicsx.results.mirror import mirror_map, mirror_vectors, whole_grid


@pytest.mark.parametrize("part", ["half", "quarter"])
def test_the_reflected_part_is_the_whole_grid(part):
    geometry = CorneaGeometry()
    reduced = build_grid(geometry, MeshParameters(10, 3, part))
    full = build_grid(geometry, MeshParameters(10, 3, "full"))
    whole = whole_grid(geometry, reduced)
    np.testing.assert_allclose(whole.nodes, full.nodes, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(whole.hexes, full.hexes)
    assert whole.facets.keys() == full.facets.keys()  # no symmetry planes on the whole cornea


@pytest.mark.parametrize("part", ["half", "quarter"])
def test_each_part_node_is_its_own_image_and_vectors_are_odd_across_the_planes(part):
    reduced = build_grid(CorneaGeometry(), MeshParameters(8, 3, part))
    source, sign = mirror_map(reduced)
    n = 8
    ijs = build_grid(CorneaGeometry(), MeshParameters(8, 3, "full")).node_ijs
    inside = (ijs[:, 0] >= n // 2) & ((ijs[:, 1] >= n // 2) if part == "quarter" else True)
    np.testing.assert_array_equal(reduced.node_ijs[source[inside]], ijs[inside])
    assert np.all(sign[inside] == 1.0)
    u = np.random.default_rng(0).normal(size=(len(reduced.nodes), 3))
    w = mirror_vectors(reduced, u)
    mirrored_x = ijs[:, 0] < n // 2
    np.testing.assert_array_equal(w[mirrored_x, 0], -u[source[mirrored_x], 0])
    np.testing.assert_array_equal(w[:, 2], u[source, 2])  # z is even about both planes
    assert np.all(np.bincount(source, minlength=len(reduced.nodes)) >= 1)  # every part node is shown


def test_the_whole_grid_is_returned_as_it_is():
    full = build_grid(CorneaGeometry(), MeshParameters(6, 3, "full"))
    assert whole_grid(CorneaGeometry(), full) is full
    assert np.array_equal(mirror_map(full)[0], np.arange(len(full.nodes)))


@pytest.mark.parametrize("part", ["half", "quarter"])
def test_every_truss_of_the_whole_cornea_has_its_image_in_the_part(part):
    from cornea_fenicsx.microstructure import build_trusswork
    from cornea_fenicsx.results.mirror import mirror_truss_map

    geometry = CorneaGeometry()
    reduced = build_grid(geometry, MeshParameters(8, 3, part))
    whole = whole_grid(geometry, reduced)
    part_tw, whole_tw = build_trusswork(reduced), build_trusswork(whole)
    index, ratio = mirror_truss_map(reduced, part_tw, whole_tw)
    np.testing.assert_array_equal(whole_tw.kind, part_tw.kind[index])
    np.testing.assert_allclose(whole_tw.length_mm, part_tw.length_mm[index], rtol=1e-12)
    assert set(np.unique(ratio)) == {1.0, 2.0}  # halved in a symmetry plane, restored here
    assert np.all(np.bincount(index, minlength=len(part_tw.kind)) >= 1)
