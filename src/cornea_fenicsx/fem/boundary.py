"""The limbus support and the symmetry planes of a reduced model, as Dirichlet conditions."""

from __future__ import annotations

import dolfinx
import numpy as np

from .mesh import FACET_TAGS


def boundary_conditions(V, cornea_mesh, limbus: str) -> list:
    """limbus 'clamped': every limbus dof fixed; 'pinned': the posterior limbus ring only (the
    section rotates freely); 'roller': none (a penalty in the forms). A reduced model's
    symmetry planes fix the normal component (u_x on x = 0, u_y on y = 0)."""
    msh, tags = cornea_mesh.mesh, cornea_mesh.facet_tags
    fdim = msh.topology.dim - 1
    limbus_dofs = dolfinx.fem.locate_dofs_topological(V, fdim, tags.find(FACET_TAGS["limbus"]))
    if limbus == "pinned":  # the posterior limbus ring: limbus dofs on the posterior surface
        posterior = dolfinx.fem.locate_dofs_topological(V, fdim, tags.find(FACET_TAGS["posterior"]))
        limbus_dofs = np.intersect1d(limbus_dofs, posterior).astype(np.int32)
    zero = np.zeros(3, dtype=dolfinx.default_scalar_type)
    if limbus == "roller":  # no Dirichlet dofs on the limbus (penalty in the forms)
        limbus_dofs = np.zeros(0, dtype=np.int32)
    bcs = [dolfinx.fem.dirichletbc(zero, limbus_dofs, V)]
    for name, comp in (("symmetry_x", 0), ("symmetry_y", 1)):
        facets = tags.find(FACET_TAGS[name])
        if cornea_mesh.comm.allreduce(len(facets)) == 0:
            continue
        dofs = dolfinx.fem.locate_dofs_topological(V.sub(comp), fdim, facets)
        bcs.append(dolfinx.fem.dirichletbc(dolfinx.default_scalar_type(0), dofs, V.sub(comp)))
    return bcs


def dirichlet_dofs(bcs) -> np.ndarray:
    """Local (unrolled) indices of every constrained dof."""
    return np.concatenate([bc.dof_indices()[0] for bc in bcs]).astype(np.int64)
