"""The paper's CFL fictitious mass (mass = "cfl"), row-lumped from the ECM's wave speed.

Rule 'paper' is the paper's rho_e = E_e dt^2/h_e^2 (h_e the shortest edge: the 1-D bar's
limit); rule '3d' is rho_e = E_e dt^2 sum_i 1/h_i^2 over the cell's three edge directions, the
Q1 hexahedron's bound (its highest mode moves in all three at once; the paper's rule is
unstable on the N_M = 26 mesh, tests/solvers/test_dr_cornea.py). E_e is the ECM's P-wave
modulus K + 4/3 (mu1 + mu2) (the fastest wave of the solid; the trusses' stiffness is
deliberately not in it, as in the paper).

Besides the solver protocol this reads the model's function space `V`, its `materials.matrix`,
`params.quadrature_degree` and `bc_dofs`: the mass is a form on the model's own space.
"""

from __future__ import annotations

import dolfinx
import dolfinx.fem.petsc as fp
import ufl
from petsc4py import PETSc

# The power-iterated lambda_max(M^-1 K) dt^2 is 4.15 at N_M = 26 with factor 1 (the limit is
# 4): the Q1 tangent slightly exceeds the wave-speed estimate.
CFL_3D_SAFETY = 1.5


def cfl_mass_vector(model, time_step: float, rule: str = "3d") -> PETSc.Vec:
    """The lumped CFL mass as a new Vec (the caller destroys it). Dirichlet dofs get the mean
    mass (their residual is zero anyway)."""
    mat = model.materials.matrix
    modulus = mat.bulk_MPa + 4.0 / 3.0 * (mat.mu1_MPa + mat.mu2_MPa)
    V = model.V
    v = ufl.TestFunction(V)
    if rule == "paper":
        inv_h2 = 1.0 / ufl.MinCellEdgeLength(V.mesh) ** 2
    else:  # reference-to-physical Jacobian columns ~ the edge vectors along the local axes
        Jac = ufl.Jacobian(V.mesh)
        inv_h2 = CFL_3D_SAFETY * sum(1.0 / ufl.inner(Jac[:, i], Jac[:, i]) for i in range(3))
    rho = modulus * time_step**2 * inv_h2
    md = {"quadrature_degree": model.params.quadrature_degree}
    form = dolfinx.fem.form(rho * ufl.inner(ufl.as_vector([1.0, 1.0, 1.0]), v) * ufl.dx(metadata=md))
    m = fp.assemble_vector(form)
    m.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    mean = m.sum() / m.getSize()
    bc_dofs = model.bc_dofs
    with m.localForm() as ml:
        owned = ml.array[: V.dofmap.index_map.size_local * 3]
        owned[bc_dofs[bc_dofs < len(owned)]] = mean
    return m
