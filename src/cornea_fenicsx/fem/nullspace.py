"""The rigid-body modes of a vector function space: the near-nullspace GAMG needs."""

from __future__ import annotations

import dolfinx.la
from petsc4py import PETSc


def rigid_body_modes(V):
    """The six rigid-body modes of V as a PETSc near-nullspace (for GAMG), and the dolfinx
    vectors holding them (keep them alive as long as the nullspace)."""
    imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    n = imap.size_local
    x = V.tabulate_dof_coordinates()[:n]
    basis = [dolfinx.la.vector(imap, bs) for _ in range(6)]
    arrays = [b.array.reshape(-1, 3)[:n] for b in basis]
    for k in range(3):
        arrays[k][:, k] = 1.0
    arrays[3][:, 0], arrays[3][:, 1] = -x[:, 1], x[:, 0]
    arrays[4][:, 0], arrays[4][:, 2] = x[:, 2], -x[:, 0]
    arrays[5][:, 2], arrays[5][:, 1] = x[:, 1], -x[:, 2]
    dolfinx.la.orthonormalize(basis)
    vecs = [b.petsc_vec for b in basis] if hasattr(basis[0], "petsc_vec") else None
    if vecs is None:
        vecs = [dolfinx.la.petsc.create_petsc_vector_wrap(b) for b in basis]
    return PETSc.NullSpace().create(vectors=vecs, comm=V.mesh.comm), basis
