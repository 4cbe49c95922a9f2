"""Custom assembly of the trusswork into dolfinx/PETSc: forces into the ghosted residual vector,
6x6 tangents into the Jacobian (paper Eq. Truss1-Truss4), all vectorised.

Ownership under MPI: a truss is evaluated by the rank that owns its owner cell (the first grid
cell containing it), so every truss counts exactly once; its two nodes belong to that cell and
are therefore local (owned or ghost) on that rank.

Tangent: the 6x6 blocks go into a separate PETSc matrix with COO preallocation (global
indices), then `J.axpy(1, T, SUBSET_NONZERO_PATTERN)` — every truss joins two nodes of one
hexahedron, so its entries lie inside the Q1 sparsity. Entries in Dirichlet rows or columns
are zeroed in the values, leaving dolfinx's unit diagonal there untouched. Above
DIRECT_INSERTION_ABOVE trusses on a rank the blocks are added into J directly instead
(MatSetValuesLocal per block): ~5x slower to insert, but without T and PETSc's COO maps, which
held ~20 % of a 255k-dof GMRES + GAMG run's peak memory (docs/performance.md).

The 6x6 blocks are evaluated TANGENT_CHUNK trusses at a time, one law per chunk: the tangent
of all trusses at once (the blocks and the kernel's temporaries, ~400 B a truss) was the peak
of every large run, ~0.45 GiB above the assembled state at 255k dofs. The forces likewise,
RESIDUAL_CHUNK at a time (their temporaries ~130 B a truss), and only each end's flat dofs are
kept (the (t, 6) dof table and the two ends' concatenation, 96 B a truss, are not; nor the
blocks' Dirichlet mask and local dofs, 60 B a truss, made per chunk instead).

What is kept a truss is 80 B: the trusses are stored in the residual's order (collagen first)
with no second, sorted copy of anything; the flat dofs as int32; the reference edge X_b − X_a
(its exact difference: the forces' rounding stays that of the edges); the rest length, the area
and its reference value, and the truss's index in the trusswork. The ends' reference positions
are kept by local dof (positions()), not by truss (it was 184 B a truss, 0.44 GB at 1M dofs).
"""

from __future__ import annotations

import numpy as np

from petsc4py import PETSc

from ..constitutive.materials import Materials
from ..microstructure.truss import truss_energy, truss_forces_and_tangents, truss_response
from ..microstructure.trusswork import COLLAGEN, Trusswork
from .dofmap import GridDofMap, owned_grid_cells


DIRECT_INSERTION_ABOVE = 250_000  # trusses on a rank (~100k dofs of the quarter model): beyond, memory first
TANGENT_CHUNK = 1 << 16           # trusses whose 6x6 blocks are evaluated at once (~20 MB of blocks)
RESIDUAL_CHUNK = 1 << 18          # trusses whose forces are evaluated at once (~35 MB of temporaries)
_ONES3 = np.ones(3)


def _row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of two (n, 3) arrays. As a matrix-vector product with ones: ~4x
    faster than einsum's "ij,ij->i", whose inner loop over three columns is the slow part."""
    return (a * b) @ _ONES3


class TrussAssembler:
    """The trusses this rank evaluates, bound to the vector function space V."""

    def __init__(self, cornea_mesh, V, dofmap: GridDofMap, trusswork: Trusswork, laws: Materials,
                 area_scale: np.ndarray | None = None):
        mine = np.zeros(len(cornea_mesh.grid.hexes), dtype=bool)
        mine[owned_grid_cells(cornea_mesh)] = True
        sel = mine[trusswork.owner_cell]
        collagen = trusswork.kind == COLLAGEN
        # this rank's trusses, collagen first: each law's are a contiguous slice
        self.index = np.concatenate([np.nonzero(sel & collagen)[0], np.nonzero(sel & ~collagen)[0]])
        self._n_collagen = int(np.count_nonzero(sel & collagen))
        nodes = trusswork.nodes[self.index]
        dofs = dofmap.dof_of_node[nodes]  # (t, 2) local block dofs
        assert np.all(dofs >= 0), "truss node not local to its owner cell's rank"
        bs = V.dofmap.index_map_bs
        self._flat_a = (bs * dofs[:, 0, None] + np.arange(3)).astype(np.int32).ravel()
        self._flat_b = (bs * dofs[:, 1, None] + np.arange(3)).astype(np.int32).ravel()
        X = cornea_mesh.grid.nodes
        self._dX = X[nodes[:, 1]] - X[nodes[:, 0]]  # (t, 3) reference edges
        imap = V.dofmap.index_map
        self._X_of_dof = np.zeros((imap.size_local + imap.num_ghosts, 3))  # reference positions
        self._X_of_dof[dofs.ravel()] = X[nodes.ravel()]
        del nodes, dofs
        self.L = trusswork.length_mm[self.index]
        scale = np.ones(len(trusswork.kind)) if area_scale is None else area_scale
        self._A_reference = trusswork.area_mm2[self.index]
        self.A = self._A_reference * scale[self.index]
        self.laws = laws
        self.V = V
        self._coo = self._is_bc = None
        self.insert_directly = len(self.L) > DIRECT_INSERTION_ABOVE

    @property
    def dofs(self) -> np.ndarray:
        """(t, 2) local block dofs of each truss's ends, in the trusses' order (`index`)."""
        bs = self.V.dofmap.index_map_bs
        return np.stack([self._flat_a[::3], self._flat_b[::3]], axis=1).astype(np.int64) // bs

    @property
    def collagen(self) -> np.ndarray:
        """Which of the trusses (in their order, `index`) are collagen fibrils: the first ones."""
        return np.arange(len(self.L)) < self._n_collagen

    # -- kinematics ------------------------------------------------------------------------
    def positions(self, u_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Deformed node positions (t, 3) of ends a and b from the local (ghosted) dof array."""
        x = self._X_of_dof + u_local.reshape(-1, 3)
        dofs = self.dofs
        return x[dofs[:, 0]], x[dofs[:, 1]]

    def _laws(self):
        """(slice of the trusses, law) per law: collagen first, then the crosslinks."""
        nc = self._n_collagen
        return (slice(0, nc), self.laws.collagen), (slice(nc, len(self.L)), self.laws.crosslink)

    def stretch_and_force(self, u_local):
        """Stretch λ and force P A (N) of every truss of this rank, in their order (`index`)."""
        xa, xb = self.positions(u_local)
        stretch, force = np.empty(len(self.L)), np.empty(len(self.L))
        for part, law in self._laws():
            with np.errstate(over="ignore", invalid="ignore"):  # non-finite on purpose: _tangent_chunks
                r = truss_forces_and_tangents(xa[part], xb[part], self.L[part], self.A[part],
                                              law.stress, want_tangent=False)
            stretch[part], force[part] = r.stretch, r.force
        return stretch, force

    # -- residual ----------------------------------------------------------------------------
    def set_area_scale(self, area_scale: np.ndarray) -> None:
        """New factors on the trusses' reference areas (one per truss of the whole trusswork),
        e.g. the damage 1 − d grown in place."""
        self.A = self._A_reference * np.asarray(area_scale, dtype=float)[self.index]

    def _edges(self, u_local: np.ndarray, start: int, stop: int) -> np.ndarray:
        """Current edge vectors x_b − x_a (stop − start, 3) of trusses start..stop−1 in the
        residual's order (collagen first)."""
        d = (np.take(u_local, self._flat_b[3 * start:3 * stop])
             - np.take(u_local, self._flat_a[3 * start:3 * stop])).reshape(-1, 3)
        d += self._dX[start:stop]
        return d

    def add_residual(self, b_local: np.ndarray, u_local: np.ndarray) -> None:
        """b += internal truss forces (local ghosted array; the caller reverse-scatters).

        The same forces as `truss_forces_and_tangents` (T_b = P A n on node b, −T_b on node a)
        by a leaner path: gathers with np.take, law evaluation on contiguous slices of one law,
        a bincount per end and chunk of at most RESIDUAL_CHUNK trusses (the temporaries of all
        trusses at once are ~130 B a truss: 0.3 GB at 1M dofs)."""
        nc, n = self._n_collagen, len(self.L)
        for first, end, law in ((0, nc, self.laws.collagen), (nc, n, self.laws.crosslink)):
            for start in range(first, end, RESIDUAL_CHUNK):
                self._add_forces(b_local, u_local, start, min(start + RESIDUAL_CHUNK, end), law)

    def _add_forces(self, b_local, u_local, start: int, stop: int, law) -> None:
        """b += the forces of trusses start..stop−1 (residual order, one law)."""
        d = self._edges(u_local, start, stop)
        length = np.sqrt(_row_dots(d, d))
        m = len(b_local)
        with np.errstate(over="ignore", invalid="ignore"):  # non-finite on purpose: see _tangent_chunks
            stress = law.stress(length / self.L[start:stop])
            d *= (stress * self.A[start:stop] / length)[:, None]  # T_b = P A (x_b − x_a)/l
            t_b = d.ravel()  # +T_b on node b, −T_b on node a: no concatenated copies
            b_local += np.bincount(self._flat_b[3 * start:3 * stop], weights=t_b, minlength=m)
            b_local -= np.bincount(self._flat_a[3 * start:3 * stop], weights=t_b, minlength=m)

    def largest_stretch_change(self, u_local: np.ndarray, du_local: np.ndarray) -> float:
        """max |λ(u + du) − λ(u)| over this rank's trusses (local ghosted arrays; 0 without
        any), RESIDUAL_CHUNK trusses at a time. Non-finite where du is."""
        worst = 0.0
        for start in range(0, len(self.L), RESIDUAL_CHUNK):
            stop = min(start + RESIDUAL_CHUNK, len(self.L))
            d = self._edges(u_local, start, stop)
            step = (np.take(du_local, self._flat_b[3 * start:3 * stop])
                    - np.take(du_local, self._flat_a[3 * start:3 * stop])).reshape(-1, 3)
            before = np.sqrt(_row_dots(d, d))
            d += step
            change = np.abs(np.sqrt(_row_dots(d, d)) - before) / self.L[start:stop]
            worst = max(worst, float(change.max()))
        return worst

    def add_tangent_action(self, y_local: np.ndarray, u_local: np.ndarray, w_local: np.ndarray) -> None:
        """y += K_t(u) w without the 6x6 blocks (local ghosted arrays; the caller reverse-scatters
        y and zeroes w on Dirichlet dofs): per truss Kaa Δw = (α − β)(n·Δw) n + β Δw on node b
        and its negative on node a, Δw = w_b − w_a, with `truss_response`'s α = A P'(λ)/L and
        β = A P(λ)/l. RESIDUAL_CHUNK trusses at a time, as the forces."""
        nc, n = self._n_collagen, len(self.L)
        for first, end, law in ((0, nc, self.laws.collagen), (nc, n, self.laws.crosslink)):
            for start in range(first, end, RESIDUAL_CHUNK):
                self._add_action(y_local, u_local, w_local, start, min(start + RESIDUAL_CHUNK, end), law)

    def _add_action(self, y_local, u_local, w_local, start: int, stop: int, law) -> None:
        """y += K_t w of trusses start..stop−1 (residual order, one law)."""
        d = self._edges(u_local, start, stop)
        a, b = self._flat_a[3 * start:3 * stop], self._flat_b[3 * start:3 * stop]
        dw = (np.take(w_local, b) - np.take(w_local, a)).reshape(-1, 3)
        length = np.sqrt(_row_dots(d, d))
        d /= length[:, None]  # n
        area, rest = self.A[start:stop], self.L[start:stop]
        with np.errstate(over="ignore", invalid="ignore"):  # non-finite on purpose: _tangent_chunks
            stretch = length / rest
            beta = law.stress(stretch) * area / length
            alpha = law.stiffness(stretch) * area / rest
            along = (alpha - beta) * _row_dots(d, dw)
            dw *= beta[:, None]
            d *= along[:, None]
            dw += d
            t_b = dw.ravel()
            m = len(y_local)
            y_local += np.bincount(b, weights=t_b, minlength=m)
            y_local -= np.bincount(a, weights=t_b, minlength=m)

    def energy(self, u_local: np.ndarray) -> float:
        """Rank-local truss energy Σ A L ψ(λ) (N mm); reduce over ranks for the total."""
        xa, xb = self.positions(u_local)
        total = 0.0
        for part, law in self._laws():
            total += truss_energy(xa[part], xb[part], self.L[part], self.A[part], law.energy)
        return total

    # -- tangent -----------------------------------------------------------------------------
    def _set_dirichlet(self, bc_dofs_local: np.ndarray) -> None:
        """Which local dofs are Dirichlet dofs (their rows and columns of a block stay zero)."""
        imap = self.V.dofmap.index_map
        bs = self.V.dofmap.index_map_bs
        self._is_bc = np.zeros(bs * (imap.size_local + imap.num_ghosts), dtype=bool)
        self._is_bc[bc_dofs_local] = True

    def _tangent_chunks(self, u_local):
        """Yield (first, end, the 6x6 blocks of trusses first..end−1 as rows of 36, zero in
        Dirichlet rows and columns, their (end − first, 6) local dofs) for chunks of at most
        TANGENT_CHUNK trusses of one law, in the residual's order (collagen first; after
        `_set_dirichlet`). The Dirichlet mask and the dofs are made per chunk: kept for all
        trusses they were 60 B a truss."""
        nc, n = self._n_collagen, len(self.L)
        for law, first, end in ((self.laws.collagen, 0, nc), (self.laws.crosslink, nc, n)):
            for start in range(first, end, TANGENT_CHUNK):
                stop = min(start + TANGENT_CHUNK, end)
                d = self._edges(u_local, start, stop)
                # a trial state far off (collagen's exp(k2 (λ-1)²) overflows) gives inf/nan on
                # purpose: the solvers see a non-finite residual and cut back, so numpy need not warn
                with np.errstate(over="ignore", invalid="ignore"):
                    r = truss_response(d, self.L[start:stop], self.A[start:stop],
                                       law.stress, law.stiffness, want_tangent=True)
                dofs = np.concatenate([self._flat_a[3 * start:3 * stop].reshape(-1, 3),
                                       self._flat_b[3 * start:3 * stop].reshape(-1, 3)], axis=1)
                fixed = self._is_bc[dofs]  # (chunk, 6)
                blocks = r.K.reshape(stop - start, 36)
                blocks *= ~(fixed[:, :, None] | fixed[:, None, :]).reshape(-1, 36)
                yield start, stop, blocks, dofs.astype(PETSc.IntType)

    def _setup_coo(self, J) -> None:
        imap = self.V.dofmap.index_map
        bs = self.V.dofmap.index_map_bs
        glob_block = imap.local_to_global(self.dofs.ravel().astype(np.int32)).reshape(-1, 2)
        glob = (bs * glob_block[:, :, None] + np.arange(3)).reshape(-1, 6)
        rows = np.repeat(glob, 6, axis=1).ravel().astype(PETSc.IntType)
        cols = np.tile(glob, (1, 6)).ravel().astype(PETSc.IntType)
        T = PETSc.Mat().create(comm=J.getComm())
        T.setSizes(J.getSizes(), bsize=1)
        T.setType(PETSc.Mat.Type.AIJ)
        T.setPreallocationCOO(rows, cols)
        self._coo = T

    def add_tangent(self, J, u_local: np.ndarray, bc_dofs_local: np.ndarray, insert: bool = False) -> None:
        """J += truss tangent, skipping Dirichlet rows and columns. J must be assembled.
        insert: set the blocks into J one by one (as above DIRECT_INSERTION_ABOVE), e.g. into a
        matrix that keeps only some of them (matrix_free.py)."""
        if self._is_bc is None:
            self._set_dirichlet(bc_dofs_local)
        if self.insert_directly or insert:
            for _, _, blocks, rows in self._tangent_chunks(u_local):
                J.setValuesLocalRCV(rows, rows, blocks, addv=PETSc.InsertMode.ADD_VALUES)
            J.assemble()
            return
        values = self.coo_values(u_local)
        if self._coo is None:
            self._setup_coo(J)
        self._coo.setValuesCOO(values, addv=PETSc.InsertMode.INSERT_VALUES)
        J.axpy(1.0, self._coo, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)

    @property
    def coo(self):
        """The COO matrix of the truss tangent (None before the first `add_tangent`)."""
        return self._coo

    def coo_values(self, u_local: np.ndarray) -> np.ndarray:
        """The 6x6 tangents in COO order (truss by truss in the residual's order, row-major),
        zero in Dirichlet rows and columns (after the first `add_tangent`, which sets the mask)."""
        values = np.empty((len(self.L), 36))
        for start, stop, blocks, _ in self._tangent_chunks(u_local):
            values[start:stop] = blocks
        return values.reshape(-1)

    def close(self) -> None:
        """Destroy the COO matrix of the tangent (built at the first `add_tangent`)."""
        if self._coo is not None:
            self._coo.destroy()
            self._coo = None
