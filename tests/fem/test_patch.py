"""Patch test of the ECM (ecm-only): a homogeneous deformation of the hexahedral cornea mesh
gives zero interior nodal forces and the analytic Mooney-Rivlin stress."""

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.constitutive.mooney_rivlin import MooneyRivlinMatrix
from cornea_fenicsx.fem import ecm


def analytic_piola(F, mat: MooneyRivlinMatrix):
    """P = dPsi/dF of the decoupled Mooney-Rivlin energy, written out by hand."""
    J = np.linalg.det(F)
    C = F.T @ F
    I1 = np.trace(C)
    I2 = 0.5 * (I1**2 - np.trace(C @ C))
    FinvT = np.linalg.inv(F).T
    dI1bar = J ** (-2 / 3) * (2 * F - 2 / 3 * I1 * FinvT)
    dI2bar = J ** (-4 / 3) * (2 * (I1 * F - F @ C) - 4 / 3 * I2 * FinvT)
    return (0.5 * mat.mu1_MPa * dI1bar + 0.5 * mat.mu2_MPa * dI2bar
            + 0.5 * mat.bulk_MPa * (J**2 - 1) * FinvT)


def test_analytic_piola_is_the_derivative_of_the_energy():
    mat = MooneyRivlinMatrix()
    rng = np.random.default_rng(3)
    F = np.eye(3) + 0.1 * rng.standard_normal((3, 3))

    def psi(F):
        J = np.linalg.det(F)
        Cb = J ** (-2 / 3) * F.T @ F
        i1, i2 = np.trace(Cb), 0.5 * (np.trace(Cb) ** 2 - np.trace(Cb @ Cb))
        return mat.bulk_MPa / 4 * (J**2 - 1 - 2 * np.log(J)) + mat.mu1_MPa / 2 * (i1 - 3) + mat.mu2_MPa / 2 * (i2 - 3)

    h = 1e-6
    fd = np.array([[(psi(F + h * E) - psi(F - h * E)) / (2 * h) for E in np.eye(9).reshape(9, 3, 3)[3 * i:3 * i + 3]]
                   for i in range(3)])
    np.testing.assert_allclose(analytic_piola(F, mat), fd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_homogeneous_deformation_patch(seed, small_model):
    import dolfinx
    import dolfinx.fem.petsc as fp
    import ufl
    from petsc4py import PETSc

    model = small_model(kind="ecm-only", n_meridian=6, n_layers=3)
    cm = model.cmesh
    rng = np.random.default_rng(seed)
    F = np.eye(3) + 0.05 * rng.standard_normal((3, 3))
    X = cm.grid.nodes[model.dofmap.node_of_dof]
    model.u.x.array[:] = (X @ (F - np.eye(3)).T).ravel()
    # interior nodal forces vanish (Q1 with 2x2x2 Gauss passes the patch test exactly)
    b = fp.assemble_vector(model.forms.residual)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    n_owned = model.V.dofmap.index_map.size_local
    forces = b.array.reshape(-1, 3)[:n_owned]
    ijs = cm.grid.node_ijs[model.dofmap.node_of_dof[:n_owned]]
    n, nl = 6, 3
    interior = (ijs[:, 2] > 0) & (ijs[:, 2] < nl) & (ijs[:, 0] > 0) & (ijs[:, 0] < n) & (ijs[:, 1] > 0) & (ijs[:, 1] < n)
    scale = MPI.COMM_WORLD.allreduce(np.abs(forces).max(), op=MPI.MAX)
    worst = MPI.COMM_WORLD.allreduce(np.abs(forces[interior]).max(initial=0.0), op=MPI.MAX)
    assert MPI.COMM_WORLD.allreduce(int(interior.sum())) == 5 * 5 * 2
    assert worst < 1e-11 * scale
    # the stress in every quadrature point is the analytic one: compare its volume average
    Fu = ufl.variable(ufl.Identity(3) + ufl.grad(model.u))
    P = ufl.diff(ecm.strain_energy(model.materials.matrix, Fu), Fu)
    dx = ufl.dx(domain=cm.mesh, metadata={"quadrature_degree": 2})
    vol = MPI.COMM_WORLD.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(1.0 * dx)))
    Pavg = np.array([[MPI.COMM_WORLD.allreduce(dolfinx.fem.assemble_scalar(dolfinx.fem.form(P[i, j] * dx)))
                      for j in range(3)] for i in range(3)]) / vol
    np.testing.assert_allclose(Pavg, analytic_piola(F, model.materials.matrix), rtol=1e-9, atol=1e-12)
