"""The mesh loaded into dolfinx (serial and MPI): counts, tags and grid indices survive."""

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.fem.mesh import FACET_TAGS


def _owned_count(tags, index_map, value):
    owned = tags.indices[tags.values == value] < index_map.size_local
    return MPI.COMM_WORLD.allreduce(int(np.count_nonzero(owned)))


@pytest.mark.parametrize("symmetry", ["full", "quarter"])
def test_loaded_mesh_matches_the_grid(symmetry, tmp_path_factory, small_mesh):
    cm = small_mesh(n_meridian=12, n_layers=3, symmetry=symmetry)
    msh, grid = cm.mesh, cm.grid
    cmap = msh.topology.index_map(3)
    assert cmap.size_global == len(grid.hexes)
    for k in (1, 2, 3):
        assert _owned_count(cm.cell_tags, cmap, k) == np.count_nonzero(grid.cell_ijk[:, 2] == k)
    fmap = msh.topology.index_map(2)
    for name, quads in grid.facets.items():
        assert _owned_count(cm.facet_tags, fmap, FACET_TAGS[name]) == len(quads)
    # grid indices of every local vertex reproduce its coordinates
    np.testing.assert_allclose(msh.geometry.x, grid.nodes[cm.node_grid_index], atol=1e-12)
    # layer tag of each local cell equals the s-range of its nodes
    dofmap = msh.geometry.dofmaps[0]
    s = grid.node_ijs[cm.node_grid_index[dofmap], 2]
    layer = np.empty(len(dofmap), dtype=int)
    layer[cm.cell_tags.indices] = cm.cell_tags.values
    np.testing.assert_array_equal(s.min(axis=1) + 1, layer)
    np.testing.assert_array_equal(s.max(axis=1), layer)
    # posterior facets lie on s = 0
    msh.topology.create_connectivity(2, 0)
    msh.topology.create_connectivity(0, 3)
    f2v = msh.topology.connectivity(2, 0)
    import dolfinx
    post = cm.facet_tags.find(FACET_TAGS["posterior"])
    verts = np.array([f2v.links(f) for f in post]) if len(post) else np.zeros((0, 4), int)
    geom_nodes = dolfinx.mesh.entities_to_geometry(msh, 0, verts.ravel().astype(np.int32)).ravel()
    assert np.all(grid.node_ijs[cm.node_grid_index[geom_nodes], 2] == 0)


@pytest.mark.parametrize("symmetry", ["full", "half"])
def test_the_mesh_made_from_the_grid_is_the_one_dolfinx_reads_from_its_msh(symmetry, small_mesh):
    """The run makes the dolfinx mesh from the grid (no gmsh); it must be what dolfinx reads from
    the cached .msh: the same nodes (to the file's last digit) and cells in the same local order
    on every rank, the same cell and facet tags."""
    from cornea_fenicsx.fem.mesh import read_msh

    cm = small_mesh(n_meridian=10, n_layers=3, symmetry=symmetry)
    data = read_msh(cm.msh_path, cm.comm)
    made, read = cm.mesh, data.mesh
    np.testing.assert_array_equal(made.geometry.input_global_indices, read.geometry.input_global_indices)
    np.testing.assert_allclose(made.geometry.x, read.geometry.x, rtol=0, atol=1e-14)  # (the file's digits)
    np.testing.assert_array_equal(made.geometry.dofmaps[0], read.geometry.dofmaps[0])
    for dim in (3, 2):
        assert made.topology.index_map(dim).size_local == read.topology.index_map(dim).size_local
    for mine, theirs in ((cm.cell_tags, data.cell_tags), (cm.facet_tags, data.facet_tags)):
        np.testing.assert_array_equal(mine.indices, theirs.indices)
        np.testing.assert_array_equal(mine.values, theirs.values)
