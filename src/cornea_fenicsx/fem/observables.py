"""What a model reports: apex displacement, central thickness, and the state gathered on rank 0
in grid node order (rank 0 gets arrays, the other ranks None).

`ModelObservables` is mixed into `CorneaModel`; it reads the model's `cmesh`, `dofmap`
(`GridDofMap`), `u`, `trusswork` and `trusses`.
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI


class ModelObservables:
    def _apex_dofs(self):
        """Local owned block dofs of the anterior and posterior apex nodes (or empty)."""
        grid = self.cmesh.grid
        n, nl = grid.params.n_meridian, grid.params.n_layers
        g = self.dofmap.node_of_dof[: self.dofmap.n_owned]
        ijs = np.where((g >= 0)[:, None], grid.node_ijs[g], -1)
        centre = (2 * ijs[:, 0] == n) & (2 * ijs[:, 1] == n)
        top = np.nonzero(centre & (ijs[:, 2] == nl))[0]
        bottom = np.nonzero(centre & (ijs[:, 2] == 0))[0]
        return top, bottom

    def _node_value(self, dofs, values):
        """The row of `values` at the one owned dof among `dofs` on any rank, on every rank."""
        local = values[dofs[0]] if len(dofs) else np.zeros(3)
        return self.cmesh.comm.allreduce(np.where(len(dofs), 1, 0) * local, op=MPI.SUM)

    def apex_displacement_mm(self) -> float:
        """z-displacement of the anterior apex node (mm, positive anteriorly)."""
        top, _ = self._apex_dofs()
        return float(self._node_value(top, self.u.x.array.reshape(-1, 3))[2])

    def central_thickness_mm(self) -> float:
        """Deformed distance between the anterior and posterior apex nodes (mm)."""
        top, bottom = self._apex_dofs()
        grid_ids = self.dofmap.node_of_dof
        X = np.where((grid_ids >= 0)[:, None], self.cmesh.grid.nodes[grid_ids], 0.0)
        pos = X + self.u.x.array.reshape(-1, 3)
        return float(np.linalg.norm(self._node_value(top, pos) - self._node_value(bottom, pos)))

    def set_displacement_from_grid(self, displacement: np.ndarray) -> None:
        """Set u from an array in grid node order (every rank passes the whole array)."""
        if self.dofmap.has_non_vertex_dofs:
            raise ValueError("vertex values do not determine a q2 displacement")
        self.u.x.array[:] = np.asarray(displacement)[self.dofmap.node_of_dof].ravel()
        self.u.x.scatter_forward()

    def gather_displacement(self):
        """u at every grid node, (n, 3), on rank 0."""
        n_owned = self.dofmap.n_owned
        grid_ids = self.dofmap.node_of_dof[:n_owned]
        values = self.u.x.array.reshape(-1, 3)[:n_owned]
        vertex = grid_ids >= 0
        parts = self.cmesh.comm.gather((grid_ids[vertex], values[vertex].copy()), root=0)
        if parts is None:
            return None
        out = np.zeros((len(self.cmesh.grid.nodes), 3))
        for ids, vals in parts:
            out[ids] = vals
        return out

    def gather_truss_state(self):
        """(stretch, force) of every truss in trusswork order, on rank 0."""
        if self.trusses is None:
            return None
        stretch, force = self.trusses.stretch_and_force(self.u.x.array)
        parts = self.cmesh.comm.gather((self.trusses.index, stretch, force), root=0)
        if parts is None:
            return None
        n = len(self.trusswork.kind)
        out_s, out_f = np.ones(n), np.zeros(n)
        for idx, st, fo in parts:
            out_s[idx], out_f[idx] = st, fo
        return out_s, out_f
