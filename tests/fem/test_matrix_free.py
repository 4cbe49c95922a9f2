"""The tangent without its matrix (fem/matrix_free.py): its action equals the assembled
Jacobian's product, and its column blocks equal the Jacobian's entries, serially and on 2
ranks (where a node column cut by the partition gives each rank its own smaller block).

The model is the coupled keratoconus cornea (damage, so trusses of every area scale), half
model at N_M = 12, clamped limbus, at a displaced state with the IOP on: a state where
collagen, crosslinks, ECM and the follower load all contribute to the tangent."""

import numpy as np
import pytest
from mpi4py import MPI

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)
from petsc4py import PETSc

from cornea_fenicsx.constitutive.damage import DamageParameters
from cornea_fenicsx.fem.mesh import create
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.fem.parameters import MMHG_TO_MPA
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters

CONE = DamageParameters(d_max=0.8, radius_mm=2.5, centre_x_mm=0.0, centre_y_mm=-1.0)


@pytest.fixture(scope="module")
def loaded():
    """(model, its assembled tangent, the matrix-free one at the same state, that state)."""
    model = CorneaModel(create(CorneaGeometry(), MeshParameters(12, 3, "half"), MPI.COMM_WORLD), damage=CONE)
    model.set_load_parameter(12.0 * MMHG_TO_MPA)
    x = model.create_vector()
    owned = x.getLocalSize()
    xyz = model.V.tabulate_dof_coordinates()[: owned // 3]
    # a smooth inflation-like field (mm), zero where the limbus is clamped
    bulge = 0.03 * np.clip(1.0 - (xyz[:, 0] ** 2 + xyz[:, 1] ** 2) / 5.3**2, 0.0, None)
    field = np.stack([0.2 * bulge * xyz[:, 0], -0.1 * bulge * xyz[:, 1], bulge], axis=1).ravel()
    field[model.bc_dofs[model.bc_dofs < owned]] = 0.0
    x.getArray()[:] = field
    K = model.create_matrix()
    model.jacobian(x, K)
    tangent = model.matrix_free_tangent()
    tangent.set_state(x)
    yield model, K, tangent, x
    tangent.close()
    for obj in (K, x):
        obj.destroy()
    model.close()


def test_the_action_is_the_assembled_product(loaded):
    """y = K w without K equals K.mult(w) to round-off, for a random w (Dirichlet dofs
    included: K's unit rows and zero columns)."""
    model, K, tangent, _ = loaded
    w, y_matrix, y_free = (model.create_vector() for _ in range(3))
    rng = PETSc.Random().create(MPI.COMM_WORLD)
    rng.setSeed(11)
    w.setRandom(rng)
    K.mult(w, y_matrix)
    tangent.mult(w, y_free)
    scale = y_matrix.norm()
    y_free.axpy(-1.0, y_matrix)
    assert y_free.norm() <= 1e-12 * scale
    for obj in (w, y_matrix, y_free, rng):
        obj.destroy()


def test_the_column_blocks_are_the_tangents_entries(loaded):
    """Every block holds K's entries among its dofs (the node column's, owned here), and its
    padding (a column cut by the partition) is a unit diagonal."""
    model, K, tangent, _ = loaded
    index, blocks = tangent.column_blocks()
    start = K.getOwnershipRange()[0]
    m = index.shape[1]
    assert m == 3 * (3 + 1) and blocks.shape == (len(index), m, m)
    for b in range(len(index)):
        valid = index[b] >= 0
        dofs = (index[b][valid] + start).astype(PETSc.IntType)
        expected = K.getValues(dofs, dofs)
        assert np.allclose(blocks[b][np.ix_(valid, valid)], expected, rtol=1e-13, atol=1e-13 * np.abs(expected).max())
        assert np.array_equal(blocks[b][np.ix_(~valid, ~valid)], np.eye(int((~valid).sum())))
        assert not blocks[b][np.ix_(valid, ~valid)].any()
    # every owned dof is in exactly one block, and the blocks are the model's node columns
    owned = index[index >= 0]
    assert np.array_equal(np.sort(owned), np.arange(K.getLocalSize()[0]))
    ids = model.column_blocks()
    assert all(len(set(ids[index[b][index[b] >= 0]])) == 1 for b in range(len(index)))
    cut = np.count_nonzero((index < 0).any(axis=1))
    assert MPI.COMM_WORLD.size > 1 or cut == 0


def test_the_blocks_follow_the_state(loaded):
    """A new state gives new blocks (the collagen stiffens with the bulge): set_state is what
    the action and the blocks are of, not the model's displacement."""
    model, K, tangent, x = loaded
    _, loaded_blocks = tangent.column_blocks()
    rest = model.create_vector()
    tangent.set_state(rest)
    try:
        _, rest_blocks = tangent.column_blocks()
    finally:
        tangent.set_state(x)
        rest.destroy()
    assert not np.allclose(rest_blocks, loaded_blocks, rtol=1e-3)
