"""The trusswork assembled into dolfinx/PETSc (serial and MPI): each truss once, residual =
gradient of the energy, tangent = derivative of the residual (trusses alone and the full model
with ECM + follower IOP), parallel results equal to a global numpy computation, Dirichlet rows.

Every field is a deterministic function of the grid (node coordinates and grid indices), so
each rank evaluates the same global field on its local dofs and every rank can compute the
global numpy reference over the whole trusswork.
"""

import numpy as np
import pytest
from mpi4py import MPI

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)
from petsc4py import PETSc

from cornea_fenicsx.microstructure.trusswork import COLLAGEN
from cornea_fenicsx.microstructure.truss import truss_energy, truss_forces_and_tangents
from cornea_fenicsx.fem.truss_assembly import TrussAssembler

N_M, N_L = 6, 3
COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module", params=["full", "quarter"])
def model(request, module_model):
    return module_model(kind="coupled", n_meridian=N_M, n_layers=N_L, symmetry=request.param)


@pytest.fixture(scope="module")
def full_model(module_model):
    return module_model(kind="coupled", n_meridian=N_M, n_layers=N_L, symmetry="full")


# -- deterministic global fields ----------------------------------------------------------------

def smooth_field(grid, amp, phase=0.0, satisfy_bcs=False):
    """(n_grid_nodes, 3) displacement, a smooth function of X; with satisfy_bcs it vanishes on the
    limbus (i or j = 0, N_M) and its normal component vanishes on the symmetry planes."""
    x, y, z = grid.nodes.T
    U = amp * np.column_stack([np.sin(0.7 * y + 1.3 * z + 0.2 + phase),
                               np.cos(0.5 * x - 0.9 * z + phase),
                               np.sin(0.3 * x + 0.8 * y + 2.0 * z + phase)])
    if satisfy_bcs:
        n = grid.params.n_meridian
        u = 2.0 * grid.node_ijs[:, 0] / n - 1.0
        v = 2.0 * grid.node_ijs[:, 1] / n - 1.0
        U *= ((1.0 - u**2) * (1.0 - v**2))[:, None]
        if grid.params.symmetry in ("half", "quarter"):
            U[:, 0] *= u
        if grid.params.symmetry == "quarter":
            U[:, 1] *= v
    return U


def local_array(model, U):
    """The ghosted local dof array (owned + ghosts) of the grid field U."""
    return np.ascontiguousarray(U[model.dofmap.node_of_dof].ravel())


def petsc_vector(model, U):
    x = model.create_vector()
    with x.localForm() as xl:
        xl.array[:] = local_array(model, U)
    return x


def owned_grid_nodes(model):
    return model.dofmap.node_of_dof[: model.V.dofmap.index_map.size_local]


def truss_residual(model, assembler, U):
    b = model.create_vector()
    with b.localForm() as bl:
        bl.set(0.0)
        assembler.add_residual(bl.array, local_array(model, U))
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    return b


def truss_energy_total(model, assembler, U):
    return COMM.allreduce(assembler.energy(local_array(model, U)), op=MPI.SUM)


def numpy_reference(model, U, D=None):
    """Global truss energy, nodal forces (n, 3) and, given D, K·D (n, 3) over the whole grid."""
    tw, X = model.trusswork, model.cmesh.grid.nodes
    laws = model.trusses.laws  # has .collagen and .crosslink
    x = X + U
    forces = np.zeros_like(X)
    KD = np.zeros_like(X)
    energy = 0.0
    for mask, law in ((tw.kind == COLLAGEN, laws.collagen), (tw.kind != COLLAGEN, laws.crosslink)):
        a, b = tw.nodes[mask, 0], tw.nodes[mask, 1]
        r = truss_forces_and_tangents(x[a], x[b], tw.length_mm[mask], tw.area_mm2[mask],
                                      law.stress, law.stiffness, want_tangent=D is not None)
        energy += truss_energy(x[a], x[b], tw.length_mm[mask], tw.area_mm2[mask], law.energy)
        np.add.at(forces, b, r.T_b)
        np.add.at(forces, a, -r.T_b)
        if D is not None:
            y = np.einsum("tij,tj->ti", r.K, np.concatenate([D[a], D[b]], axis=1))
            np.add.at(KD, a, y[:, :3])
            np.add.at(KD, b, y[:, 3:])
    return energy, forces, KD


def q1_zero_matrix(model):
    """The Jacobian's matrix with its Q1 pattern in place (assembled once, then zeroed)."""
    import dolfinx.fem.petsc as fp

    J = model.create_matrix()
    fp.assemble_matrix(J, model.forms.jacobian)
    J.assemble()
    J.zeroEntries()
    return J


def fresh_assembler(model):
    """A truss assembler of its own, so the model's cached COO layout stays untouched."""
    return TrussAssembler(model.cmesh, model.V, model.dofmap, model.trusswork, model.trusses.laws)


# -- ownership ---------------------------------------------------------------------------------

def test_each_truss_evaluated_exactly_once(model):
    total = len(model.trusswork.kind)
    mine = model.trusses.index
    assert COMM.allreduce(len(mine), op=MPI.SUM) == total
    everything = np.sort(np.concatenate(COMM.allgather(mine)))
    np.testing.assert_array_equal(everything, np.arange(total))
    # the local dofs of each truss end hold that truss's reference nodes
    g = model.dofmap.node_of_dof
    np.testing.assert_array_equal(g[model.trusses.dofs], model.trusswork.nodes[mine])


# -- residual ----------------------------------------------------------------------------------

@pytest.mark.parametrize("amp", [1e-2, 4e-2])
def test_truss_residual_equals_global_numpy(model, amp):
    """Owned entries, global norm and total energy equal a numpy computation over the whole
    trusswork to 1e-12: serial and parallel give the same numbers."""
    U = smooth_field(model.cmesh.grid, amp)
    energy_ref, forces_ref, _ = numpy_reference(model, U)
    b = truss_residual(model, model.trusses, U)
    scale = np.abs(forces_ref).max()
    np.testing.assert_allclose(b.array.reshape(-1, 3), forces_ref[owned_grid_nodes(model)],
                               rtol=0, atol=1e-12 * scale)
    assert b.norm() == pytest.approx(np.linalg.norm(forces_ref), rel=1e-12)
    assert truss_energy_total(model, model.trusses, U) == pytest.approx(energy_ref, rel=1e-12)
    b.destroy()


@pytest.mark.parametrize("chunk", [7, 1000])
def test_truss_residual_in_chunks_equals_the_numpy_reference(model, chunk, monkeypatch):
    """The forces evaluated RESIDUAL_CHUNK trusses at a time (chunks that split each law's
    trusses, a last one shorter) are those of the whole trusswork at once."""
    from cornea_fenicsx.fem import truss_assembly

    U = smooth_field(model.cmesh.grid, 4e-2)
    _, forces_ref, _ = numpy_reference(model, U)
    monkeypatch.setattr(truss_assembly, "RESIDUAL_CHUNK", chunk)
    b = truss_residual(model, model.trusses, U)
    np.testing.assert_allclose(b.array.reshape(-1, 3), forces_ref[owned_grid_nodes(model)],
                               rtol=0, atol=1e-12 * np.abs(forces_ref).max())
    b.destroy()


@pytest.mark.parametrize("amp", [1e-2, 4e-2])
def test_truss_residual_is_the_energy_gradient(model, amp):
    """R·d = d/dt E(u + t d), fourth-order central differences of the MPI-reduced energy."""
    grid = model.cmesh.grid
    U, D = smooth_field(grid, amp), smooth_field(grid, 1.0, phase=1.0)
    b = truss_residual(model, model.trusses, U)
    d = petsc_vector(model, D)
    exact = b.dot(d)
    h = 1e-5

    def E(t):
        return truss_energy_total(model, model.trusses, U + t * D)

    fd = (-E(2 * h) + 8 * E(h) - 8 * E(-h) + E(-2 * h)) / (12 * h)
    assert abs(exact) > 1e-3
    assert fd == pytest.approx(exact, rel=1e-8)
    b.destroy()
    d.destroy()


# -- tangent -------------------------------------------------------------------------------------

@pytest.mark.parametrize("amp", [1e-2, 4e-2])
def test_truss_tangent_equals_residual_derivative(model, amp):
    """Assembled truss-only tangent times d equals (R(u + h d) − R(u − h d)) / 2h and the global
    numpy K·d (1e-12); no Dirichlet handling."""
    grid = model.cmesh.grid
    U, D = smooth_field(grid, amp), smooth_field(grid, 1.0, phase=1.0)
    assembler = fresh_assembler(model)
    J = q1_zero_matrix(model)
    assembler.add_tangent(J, local_array(model, U), np.zeros(0, dtype=np.int64))
    d = petsc_vector(model, D)
    Jd = J.createVecLeft()
    J.mult(d, Jd)

    _, _, KD_ref = numpy_reference(model, U, D)
    np.testing.assert_allclose(Jd.array.reshape(-1, 3), KD_ref[owned_grid_nodes(model)],
                               rtol=0, atol=1e-12 * np.abs(KD_ref).max())
    assert Jd.norm() == pytest.approx(np.linalg.norm(KD_ref), rel=1e-12)

    h = 1e-6
    rp = truss_residual(model, assembler, U + h * D)
    rm = truss_residual(model, assembler, U - h * D)
    fd = (rp.array - rm.array) / (2 * h)
    err = COMM.allreduce(float(np.sum((fd - Jd.array) ** 2)), op=MPI.SUM) ** 0.5
    assert err <= 1e-7 * Jd.norm()
    # symmetric (conservative trusses)
    assert J.isSymmetric(tol=1e-12 * J.norm())
    for obj in (J, d, Jd, rp, rm):
        obj.destroy()


def test_truss_tangent_repeat_is_not_accumulated(model):
    """A second add_tangent on a re-zeroed matrix gives the same matrix (COO insert, not add)."""
    U = smooth_field(model.cmesh.grid, 2e-2)
    assembler = fresh_assembler(model)
    J = q1_zero_matrix(model)
    none = np.zeros(0, dtype=np.int64)
    assembler.add_tangent(J, local_array(model, U), none)
    J1 = J.copy()
    J.zeroEntries()
    assembler.add_tangent(J, local_array(model, U), none)
    J1.axpy(-1.0, J)
    assert J1.norm() <= 1e-14 * J.norm()
    J.destroy()
    J1.destroy()


@pytest.mark.parametrize("amp", [1e-2, 4e-2])
def test_full_jacobian_equals_residual_derivative(model, amp):
    """model.jacobian (ECM via UFL + follower IOP at 15 mmHg + trusses + Dirichlet rows) times d
    equals central differences of model.residual, for u and d satisfying the BCs."""
    grid = model.cmesh.grid
    model.set_iop_mmHg(15.0)
    try:
        U = smooth_field(grid, amp, satisfy_bcs=True)
        D = smooth_field(grid, 1.0, phase=1.0, satisfy_bcs=True)
        x, d = petsc_vector(model, U), petsc_vector(model, D)
        J = model.create_matrix()
        model.jacobian(x, J)
        Jd = J.createVecLeft()
        J.mult(d, Jd)
        h = 1e-6
        rp, rm = model.create_vector(), model.create_vector()
        model.residual(petsc_vector(model, U + h * D), rp)
        model.residual(petsc_vector(model, U - h * D), rm)
        fd = rp.copy()
        fd.axpy(-1.0, rm)
        fd.scale(1.0 / (2 * h))
        fd.axpy(-1.0, Jd)
        assert Jd.norm() > 0
        assert fd.norm() <= 1e-7 * Jd.norm()
        # the pressure term is really in there: its linearisation alone is not negligible
        model.set_iop_mmHg(0.0)
        J0 = model.create_matrix()
        model.jacobian(x, J0)
        J0.axpy(-1.0, J)
        assert J0.norm() > 1e-6 * J.norm()
    finally:
        model.set_iop_mmHg(0.0)


# -- Dirichlet handling ------------------------------------------------------------------------

def _global_bc_dofs(model):
    imap, bs = model.V.dofmap.index_map, model.V.dofmap.index_map_bs
    local = model.bc_dofs
    glob = bs * imap.local_to_global((local // bs).astype(np.int32)) + local % bs
    return np.unique(np.concatenate(COMM.allgather(glob)))


def test_dirichlet_rows_and_columns_are_identity(model):
    U = smooth_field(model.cmesh.grid, 2e-2, satisfy_bcs=True)
    x = petsc_vector(model, U)
    J = model.create_matrix()
    model.set_iop_mmHg(15.0)
    try:
        model.jacobian(x, J)
    finally:
        model.set_iop_mmHg(0.0)
    bc = _global_bc_dofs(model)
    assert len(bc) > 0
    ai, aj, av = J.getValuesCSR()
    rstart, rend = J.getOwnershipRange()
    rows = np.repeat(np.arange(rstart, rend), np.diff(ai))
    row_bc, col_bc = np.isin(rows, bc), np.isin(aj, bc)
    diag = rows == aj
    # bc rows and columns: 1 on the diagonal, 0 elsewhere
    np.testing.assert_array_equal(av[(row_bc | col_bc) & diag], 1.0)
    np.testing.assert_array_equal(av[(row_bc | col_bc) & ~diag], 0.0)
    # ... while the pattern really couples free rows to bc columns (the check is not empty)
    coupled = COMM.allreduce(int(np.count_nonzero(~row_bc & col_bc)), op=MPI.SUM)
    assert coupled > 0
    # a few entries by getValues, on owned bc rows
    owned_bc = bc[(bc >= rstart) & (bc < rend)][:5]
    for r in owned_bc:
        cols, vals = J.getRow(int(r))
        np.testing.assert_array_equal(vals[cols == r], [1.0])
        assert np.all(vals[cols != r] == 0.0)
    # free rows keep non-zero truss/ECM entries
    assert np.any(av[~row_bc & ~col_bc] != 0.0)
    J.destroy()


def test_residual_at_dirichlet_dofs(model):
    """Zero at bc dofs when u satisfies the BCs, and x − g (g = 0) when it does not."""
    grid = model.cmesh.grid
    bc = _global_bc_dofs(model)
    model.set_iop_mmHg(15.0)
    try:
        for satisfy in (True, False):
            U = smooth_field(grid, 2e-2, satisfy_bcs=satisfy)
            x, b = petsc_vector(model, U), model.create_vector()
            model.residual(x, b)
            rstart, rend = b.getOwnershipRange()
            mine = bc[(bc >= rstart) & (bc < rend)] - rstart
            expected = 0.0 if satisfy else x.array[mine]
            np.testing.assert_array_equal(b.array[mine], expected)
            free = np.setdiff1d(np.arange(rend - rstart), mine)
            assert COMM.allreduce(float(np.abs(b.array[free]).max(initial=0.0)), op=MPI.MAX) > 0
            if not satisfy:
                assert COMM.allreduce(float(np.abs(x.array[mine]).max(initial=0.0)), op=MPI.MAX) > 0
    finally:
        model.set_iop_mmHg(0.0)


def test_model_residual_norm_parallel_equals_numpy_trusses_plus_ecm(full_model, small_model):
    """The full model's truss part, assembled through model.residual at zero IOP and without ECM
    (ecm-only model subtracted), equals the global numpy truss forces on the free dofs."""
    m = full_model
    cm = m.cmesh
    ecm = small_model(kind="ecm-only", n_meridian=N_M, n_layers=N_L, symmetry="full")  # on cm: the shared mesh
    U = smooth_field(cm.grid, 2e-2, satisfy_bcs=True)
    x = petsc_vector(m, U)
    b, b_ecm = m.create_vector(), ecm.create_vector()
    m.residual(x, b)
    ecm.residual(x, b_ecm)
    b.axpy(-1.0, b_ecm)
    _, forces_ref, _ = numpy_reference(m, U)
    ref = forces_ref[owned_grid_nodes(m)].ravel()
    bc = _global_bc_dofs(m)
    rstart, rend = b.getOwnershipRange()
    ref[bc[(bc >= rstart) & (bc < rend)] - rstart] = 0.0
    np.testing.assert_allclose(b.array, ref, rtol=0, atol=1e-12 * np.abs(forces_ref).max())
    ijs = cm.grid.node_ijs
    limbus = np.any((ijs[:, :2] == 0) | (ijs[:, :2] == N_M), axis=1)
    assert b.norm() == pytest.approx(np.linalg.norm(forces_ref[~limbus]), rel=1e-12)
