"""From the grid of N_M / 2 to the grid of N_M: the coarse level of DR's two-grid mass.

The structured grid is nested (geometry/grid.py: equally spaced in the square the disk is
mapped from, the same columns through the thickness): coarse node (i, j, s) is fine node
(2i, 2j, s). So the transfer needs no search, only the grid indices:

* P, coarse → fine: bilinear in (i, j) at equal s, per component: a fine node on an even
  line takes its coarse node's value, between two lines their mean, at a cell's centre the
  mean of its four. Rows of constrained fine dofs and columns of constrained coarse dofs are
  zero, so a coarse correction never moves a Dirichlet dof.
* The coarse state, injected: u_c(i, j, s) = u(2i, 2j, s), with the fine model's IOP,
  damage severity and materials.

Both models are distributed by dolfinx on their own, so a node's dofs may live on different
ranks on the two grids: every rank learns the global block index of every node of either
grid (an allgather of the owned ones, 16 B a node), and the injection is a PETSc scatter.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from ..errors import InputError


def _owned_nodes(model):
    """(flat grid ids, global block indices, constrained mask (k, 3)) of the nodes whose dofs
    this rank owns."""
    imap, bs = model.V.dofmap.index_map, model.V.dofmap.index_map_bs
    nodes = model.dofmap.node_of_dof[: imap.size_local]
    flat = model.cmesh.grid.flat_ids[nodes]
    constrained = np.zeros(bs * imap.size_local, dtype=bool)
    constrained[model.bc_dofs[model.bc_dofs < bs * imap.size_local]] = True
    return flat, imap.local_range[0] + np.arange(imap.size_local), constrained.reshape(-1, bs)


def _everyone(comm, flat, blocks, constrained, size: int):
    """Every rank's owned nodes gathered: global block and constrained mask by flat id."""
    parts = comm.allgather((flat, blocks, constrained))
    block_of = np.full(size, -1, dtype=np.int64)
    fixed = np.zeros((size, 3), dtype=bool)
    for f, b, c in parts:
        block_of[f], fixed[f] = b, c
    return block_of, fixed


class GridTransfer:
    """P (coarse → fine) and the injected coarse state, between two models of the same scene
    on nested grids (module docstring). Owns P and the injection's scatter: `close()`."""

    def __init__(self, fine, coarse):
        fp, cp = fine.cmesh.grid.params, coarse.cmesh.grid.params  # (fine, coarse MeshParameters)
        if (fp.n_meridian != 2 * cp.n_meridian or fp.n_layers != cp.n_layers
                or fp.symmetry != cp.symmetry):
            raise InputError("mesh", "the coarse grid must have n_meridian / 2, the same n_layers "
                             "and the same symmetry as the fine one")
        self.fine, self.coarse = fine, coarse
        comm = fine.comm
        n_f, n_c = fp.n_meridian + 1, cp.n_meridian + 1
        f_flat, f_blocks, f_fixed = _owned_nodes(fine)
        c_flat, c_blocks, c_fixed = _owned_nodes(coarse)
        fine_block, _ = _everyone(comm, f_flat, f_blocks, f_fixed, n_f * n_f * (fp.n_layers + 1))
        coarse_block, coarse_fixed = _everyone(comm, c_flat, c_blocks, c_fixed, n_c * n_c * (cp.n_layers + 1))
        f_ijs = _ijs(f_flat, n_f)
        self.P = self._prolongation(comm, f_ijs, f_fixed, coarse_block, coarse_fixed, n_c, 3 * len(c_flat))
        c_ijs = _ijs(c_flat, n_c)
        source = fine_block[(2 * c_ijs[:, 0]) + n_f * (2 * c_ijs[:, 1] + n_f * c_ijs[:, 2])]
        if np.any(source < 0):
            raise InputError("mesh", "the coarse grid's nodes are not nodes of the fine grid")
        self._inject = _injection(fine, coarse, source, c_blocks)

    @staticmethod
    def _prolongation(comm, f_ijs, f_fixed, coarse_block, coarse_fixed, n_c: int, n_local_cols: int) -> PETSc.Mat:
        """P's local rows (the owned fine dofs) with global coarse columns; its columns split as
        the coarse vectors (n_local_cols here)."""
        i, j, s = f_ijs.T
        rows, cols, vals = [], [], []
        for di in (0, 1):  # the (up to) four coarse nodes around a fine node
            for dj in (0, 1):
                w = np.where(i % 2 == 0, 1.0 - di, 0.5) * np.where(j % 2 == 0, 1.0 - dj, 0.5)
                flat = (i // 2 + di * (i % 2)) + n_c * ((j // 2 + dj * (j % 2)) + n_c * s)
                node = np.where(w > 0, flat, 0)
                for comp in range(3):
                    keep = (w > 0) & ~f_fixed[:, comp] & ~coarse_fixed[node, comp] & (coarse_block[node] >= 0)
                    rows.append(3 * np.nonzero(keep)[0] + comp)
                    cols.append(3 * coarse_block[node[keep]] + comp)
                    vals.append(w[keep])
        rows, cols, vals = (np.concatenate(a) for a in (rows, cols, vals))
        order = np.lexsort((cols, rows))
        n_rows = 3 * len(f_ijs)
        ai = np.searchsorted(rows[order], np.arange(n_rows + 1)).astype(PETSc.IntType)
        P = PETSc.Mat().createAIJ(((n_rows, PETSc.DETERMINE), (n_local_cols, PETSc.DETERMINE)),
                                  csr=(ai, cols[order].astype(PETSc.IntType), vals[order]), comm=comm)
        P.assemble()
        return P

    def coarse_state(self, x_fine: PETSc.Vec, x_coarse: PETSc.Vec) -> None:
        """x_coarse = the injected x_fine; the coarse model at the fine one's IOP, damage
        severity and materials."""
        fine, coarse = self.fine, self.coarse
        self._inject.scatter(x_fine, x_coarse, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        coarse.set_load_parameter(fine.load_parameter)
        if coarse.damage_severity != fine.damage_severity:
            coarse.set_damage_severity(fine.damage_severity)
        if coarse.materials is not fine.materials:
            coarse.set_materials(fine.materials)

    def close(self) -> None:
        for obj in (self.P, self._inject):
            obj.destroy()


def _injection(fine, coarse, source: np.ndarray, targets: np.ndarray) -> PETSc.Scatter:
    """The scatter from the fine dofs of the blocks `source` (global) to the coarse dofs of
    the owned blocks `targets` (global), component by component."""
    def dofs(blocks):
        return PETSc.IS().createGeneral((3 * blocks[:, None] + np.arange(3)).ravel().astype(PETSc.IntType),
                                        comm=fine.comm)

    x_f, x_c, from_is, to_is = fine.create_vector(), coarse.create_vector(), dofs(source), dofs(targets)
    try:
        return PETSc.Scatter().create(x_f, from_is, x_c, to_is)
    finally:
        for obj in (x_f, x_c, from_is, to_is):
            obj.destroy()


def _ijs(flat: np.ndarray, n1: int) -> np.ndarray:
    """(i, j, s) of flat grid ids i + n1 (j + n1 s)."""
    return np.stack([flat % n1, (flat // n1) % n1, flat // (n1 * n1)], axis=1)


def coarse_mesh(fine_cmesh):
    """The mesh of N_M / 2 (the same N_L and symmetry) whose nodes are the fine mesh's nodes
    (2i, 2j, s), wherever those are (a moved or reference mesh included)."""
    import dataclasses

    from ..geometry.grid import node_indices
    from .mesh import create, with_nodes

    grid = fine_cmesh.grid
    params = dataclasses.replace(grid.params, n_meridian=grid.params.n_meridian // 2, reference_nodes="")
    n1 = grid.params.n_meridian + 1
    fine_of = np.full(n1 * n1 * (grid.params.n_layers + 1), -1, dtype=np.int64)
    fine_of[grid.flat_ids] = np.arange(len(grid.nodes))
    ijs = node_indices(params) * [2, 2, 1]
    coarse = create(fine_cmesh.geometry, params, fine_cmesh.comm)
    return with_nodes(coarse, grid.nodes[fine_of[ijs[:, 0] + n1 * (ijs[:, 1] + n1 * ijs[:, 2])]])


class TwoGridLevels:
    """The coarse level of DR's two-grid mass for `fine` (solvers/dynamic_relaxation/
    two_grid_mass.py): the fine model's matrix-free tangent, the coarse model (owned: closed
    with this), P and the injected coarse state."""

    def __init__(self, fine, coarse):
        self.coarse = coarse
        if coarse.trusses is not None:  # memory first, as on large meshes (truss_assembly.py)
            coarse.trusses.insert_directly = True
        self.transfer = GridTransfer(fine, coarse)
        self.P = self.transfer.P
        self.fine = fine.matrix_free_tangent()

    def coarse_state(self, x_fine: PETSc.Vec, x_coarse: PETSc.Vec) -> None:
        self.transfer.coarse_state(x_fine, x_coarse)

    def close(self) -> None:
        self.fine.close()
        self.transfer.close()
        self.coarse.close()
