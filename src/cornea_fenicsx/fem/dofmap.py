"""The one map between grid nodes (grid order, `geometry.grid`) and the dofs of a vector
function space on this rank, and the grid cells this rank owns."""

from __future__ import annotations

import numpy as np


class GridDofMap:
    """node_of_dof: local block dof (owned, then ghosts) -> grid node, -1 for the non-vertex
    dofs of q2; dof_of_node: grid node -> local block dof, -1 where the node is not on this rank."""

    def __init__(self, cornea_mesh, V):
        geom = cornea_mesh.mesh.geometry.dofmaps[0]
        cell_dofs = V.dofmap.list[:, : geom.shape[1]]  # vertex dofs come first (also for q2)
        imap = V.dofmap.index_map
        self.n_owned = imap.size_local
        self.node_of_dof = np.full(imap.size_local + imap.num_ghosts, -1, dtype=np.int64)
        self.node_of_dof[cell_dofs.ravel()] = cornea_mesh.node_grid_index[geom.ravel()]
        self.dof_of_node = np.full(len(cornea_mesh.grid.nodes), -1, dtype=np.int64)
        vertex = self.node_of_dof >= 0
        self.dof_of_node[self.node_of_dof[vertex]] = np.nonzero(vertex)[0]

    @property
    def has_non_vertex_dofs(self) -> bool:
        return bool(np.any(self.node_of_dof < 0))


def owned_grid_cells(cornea_mesh) -> np.ndarray:
    """Grid cell index of every cell this rank owns."""
    grid, msh = cornea_mesh.grid, cornea_mesh.mesh
    n_owned = msh.topology.index_map(3).size_local
    ijs = grid.node_ijs[cornea_mesh.node_grid_index[msh.geometry.dofmaps[0][:n_owned]]]
    lo = ijs.min(axis=1)
    ci0, cj0 = grid.cell_ijk[:, 0].min(), grid.cell_ijk[:, 1].min()
    ni = grid.cell_ijk[:, 0].max() - ci0 + 1
    nj = grid.cell_ijk[:, 1].max() - cj0 + 1
    return (lo[:, 0] - ci0) + ni * ((lo[:, 1] - cj0) + nj * lo[:, 2])
