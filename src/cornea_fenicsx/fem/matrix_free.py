"""The tangent without its matrix: its action and its column blocks, at a state of its own.

Dynamic relaxation's two-grid mass (solvers/dynamic_relaxation/two_grid_mass.py) holds no
assembled fine tangent: the memory of the fine level is then the model's alone. What it needs
of the fine tangent K(x_m) at the mass's state x_m:

* its action y = K w, as the assembled Jacobian gives it (unit rows, zero columns for the
  Dirichlet dofs): the ECM and the follower IOP by the compiled UFL action of the Jacobian
  form, evaluated at a Function of its own (so the model's displacement, which every residual
  sets, is left alone), the trusses by `TrussAssembler.add_tangent_action`;
* its column blocks: the entries of K between the dofs of one node column through the
  thickness (`CorneaModel.column_blocks`), owned by this rank. They are assembled into a
  matrix whose sparsity holds nothing else, with PETSc told to drop every other entry
  (MAT_NEW_NONZERO_LOCATIONS false): ~m entries a row (m = 3 (N_L + 1)) instead of the
  tangent's ~80, and destroyed once read. A column cut by the partition gives each rank the
  block of its own dofs (smaller blocks, padded with unit rows).
"""

from __future__ import annotations

import dolfinx
import dolfinx.fem.petsc as fp
import numpy as np
import ufl
from petsc4py import PETSc

from .forms import JIT_OPTIONS


class MatrixFreeTangent:
    """K(x_m) w without K, and K's column blocks (module docstring), for one model.

    set_state(x)     x_m = x (the state the action and the blocks are of)
    mult(w, y)       y = K(x_m) w
    column_blocks()  (index, blocks): index (b, m) of local owned dofs, -1 padding; blocks
                     (b, m, m) the entries of K(x_m) among them (1 on padded diagonals).
                     It sets the model's displacement to x_m (the Jacobian form reads it).
    Collective. The action's form is compiled at construction (JIT-cached like the others).
    `close()` destroys its work vector."""

    def __init__(self, model):
        self.model = model
        V = model.V
        self.state = dolfinx.fem.Function(V, name="tangent_state")
        self._w = dolfinx.fem.Function(V)
        jacobian = ufl.replace(model.forms.jacobian_ufl, {model.u: self.state})
        self._action = dolfinx.fem.form(ufl.action(jacobian, self._w), jit_options=JIT_OPTIONS)
        imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
        self._n_owned = bs * imap.size_local
        self._is_bc = np.zeros(bs * (imap.size_local + imap.num_ghosts), dtype=bool)
        self._is_bc[model.bc_dofs] = True
        self._owned_bc = np.nonzero(self._is_bc[: self._n_owned])[0]
        self._out = model.create_vector()
        self.index = _local_column_blocks(model.column_blocks(), bs)

    def set_state(self, x: PETSc.Vec) -> None:
        x.copy(self.state.x.petsc_vec)  # (the owned values; the ghosts next)
        self.state.x.scatter_forward()

    def mult(self, w: PETSc.Vec, y: PETSc.Vec) -> None:
        """y = K w: the form's action and the trusses' with w zero on Dirichlet dofs (K's zero
        columns), then y = w there (K's unit rows)."""
        wl = self._w.x.array
        wl[: self._n_owned] = w.getArray(readonly=True)
        self._w.x.scatter_forward()
        wl[self._is_bc] = 0.0
        out = self._out  # ghosted (y, as PETSc makes it for the shell, need not be)
        with out.localForm() as ol:
            ol.set(0.0)
        fp.assemble_vector(out, self._action)
        trusses = self.model.trusses
        if trusses is not None:
            with out.localForm() as ol:
                trusses.add_tangent_action(ol.array, self.state.x.array, wl)
        out.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        ya = y.getArray()
        ya[:] = out.getArray(readonly=True)
        owned_bc = self._owned_bc
        ya[owned_bc] = w.getArray(readonly=True)[owned_bc]

    def close(self) -> None:
        self._out.destroy()

    def column_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """The column blocks of K(x_m) (the class docstring)."""
        model, index = self.model, self.index
        A, values = _block_pattern_matrix(model.V, index)
        try:
            model.set_state(self.state.x.petsc_vec)  # the compiled Jacobian reads model.u
            fp.assemble_matrix(A, model.forms.jacobian, bcs=model.bcs, diag=1.0)
            A.assemble()
            if model.trusses is not None:
                model.trusses.add_tangent(A, model.u.x.array, model.bc_dofs, insert=True)
        finally:
            A.destroy()  # the values stay: they are our array
        return index, _dense_blocks(values, index)


def _local_column_blocks(block_ids: np.ndarray, bs: int) -> np.ndarray:
    """(b, m) local owned dofs of each column block on this rank, -1 where a block has fewer
    than m (a column cut by the partition). Blocks hold whole nodes, so m is a multiple of bs."""
    _, local, counts = np.unique(block_ids, return_inverse=True, return_counts=True)
    m = int(counts.max()) if len(counts) else bs
    order = np.argsort(local, kind="stable")
    slot = np.arange(len(order)) - np.repeat(np.cumsum(counts) - counts, counts)
    index = np.full((len(counts), m), -1, dtype=np.int64)
    index[local[order], slot] = order
    return index


def _block_pattern_matrix(V, index: np.ndarray) -> tuple[PETSc.Mat, np.ndarray]:
    """An AIJ matrix on V's layout whose rows hold only their column block's entries, with
    dolfinx's local-to-global map, dropping any other entry set into it; and its values array,
    which PETSc fills in place (its CSR arrays are these numpy arrays: no copy to read back).
    Every block is this rank's, so the matrix has no off-process columns."""
    imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    n = bs * imap.size_local
    valid = index >= 0
    counts = valid.sum(axis=1)
    block_of = np.empty(n, dtype=np.int64)
    block_of[index[valid]] = np.nonzero(valid)[0]
    ai = np.zeros(n + 1, dtype=PETSc.IntType)
    np.cumsum(counts[block_of], out=ai[1:])
    # a block's members ascend (`_local_column_blocks`), so each row's (local) columns are sorted
    members = np.where(valid, index, 0).astype(PETSc.IntType)
    aj = members[block_of][valid[block_of]]
    av = np.zeros(len(aj))
    comm = V.mesh.comm
    csr = (ai, aj, av) if comm.size == 1 else (
        (ai, aj, av), (np.zeros(n + 1, dtype=PETSc.IntType), np.zeros(0, dtype=PETSc.IntType), np.zeros(0)))
    A = PETSc.Mat().createAIJWithArrays(((n, PETSc.DETERMINE), (n, PETSc.DETERMINE)), csr, comm=comm)
    A.setBlockSize(bs)  # (after: the constructor leaves 1) dolfinx inserts node blocks
    blocks = imap.local_to_global(np.arange(imap.size_local + imap.num_ghosts, dtype=np.int32))
    lgmap = PETSc.LGMap().create(blocks.astype(PETSc.IntType), bsize=bs, comm=comm)
    A.setLGMap(lgmap, lgmap)
    lgmap.destroy()
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_LOCATIONS, False)
    return A, av


ROWS_AT_ONCE = 1 << 16  # rows of the block matrix read into the dense blocks at once


def _dense_blocks(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """The block matrix's values (`_block_pattern_matrix`: row by row, each row its block's
    valid members in ascending order) as dense (b, m, m) blocks, 1 on padded diagonals: row
    r of block b at slot k holds dense[b, k, :c], c the block's valid members. Read
    ROWS_AT_ONCE rows at a time."""
    b, m = index.shape
    valid = index >= 0
    block = np.empty(int(valid.sum()), dtype=np.int64)
    slot = np.empty_like(block)
    block[index[valid]], slot[index[valid]] = np.nonzero(valid)
    lengths = valid.sum(axis=1)[block]
    ai = np.concatenate([[0], np.cumsum(lengths)])
    dense = np.zeros((b, m, m))
    for r0 in range(0, len(block), ROWS_AT_ONCE):
        r1 = min(r0 + ROWS_AT_ONCE, len(block))
        rows = np.repeat(np.arange(r0, r1), lengths[r0:r1])
        within = np.arange(ai[r0], ai[r1]) - np.repeat(ai[r0:r1], lengths[r0:r1])  # the column's slot
        dense[block[rows], slot[rows], within] = values[ai[r0]:ai[r1]]
    pad_b, pad_s = np.nonzero(~valid)
    dense[pad_b, pad_s, pad_s] = 1.0
    return dense
