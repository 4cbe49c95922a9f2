"""From the grid of N_M / 2 to the grid of N_M (fem/grid_transfer.py), serially and on 2 ranks,
where the two models are partitioned independently: the coarse mesh's nodes are the fine
mesh's (2i, 2j, s), P is bilinear in the grid indices and never touches a Dirichlet dof, and
injecting P x_c gives x_c back."""

import dataclasses

import numpy as np
import pytest
from mpi4py import MPI

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)

from cornea_fenicsx.errors import InputError
from cornea_fenicsx.fem.grid_transfer import GridTransfer, coarse_mesh
from cornea_fenicsx.fem.mesh import create, with_nodes
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.fem.parameters import MMHG_TO_MPA
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters


@pytest.fixture(scope="module")
def pair():
    fine = CorneaModel(create(CorneaGeometry(), MeshParameters(16, 3, "quarter"), MPI.COMM_WORLD))
    coarse = CorneaModel(coarse_mesh(fine.cmesh))
    transfer = GridTransfer(fine, coarse)
    yield fine, coarse, transfer
    transfer.close()
    fine.close()
    coarse.close()


def _linear(model, halve: bool) -> np.ndarray:
    """A field linear in the grid indices (i, j, s), per component, at the owned dofs; on the
    fine grid in units of the coarse one's (i, j halved)."""
    owned = model.V.dofmap.index_map.size_local
    ijs = model.cmesh.grid.node_ijs[model.dofmap.node_of_dof[:owned]].astype(float)
    if halve:
        ijs[:, :2] /= 2.0
    i, j, s = ijs.T
    return np.stack([i + 2 * j, 3 * s - i, 0.5 * j + 1.0], axis=1).ravel()


def _constrained(model) -> np.ndarray:
    n = model.create_vector()
    mask = np.zeros(n.getLocalSize(), dtype=bool)
    mask[model.bc_dofs[model.bc_dofs < len(mask)]] = True
    n.destroy()
    return mask


def test_the_coarse_nodes_are_fine_nodes():
    """Coarse node (i, j, s) is fine node (2i, 2j, s), also on a moved fine mesh."""
    fine = create(CorneaGeometry(), MeshParameters(16, 3, "half"), MPI.COMM_WORLD)
    moved = with_nodes(fine, fine.grid.nodes * [1.0, 1.0, 1.1])
    for mesh in (fine, moved):
        coarse = coarse_mesh(mesh)
        assert coarse.grid.params == dataclasses.replace(mesh.grid.params, n_meridian=8)
        key = {tuple(ijs): k for k, ijs in enumerate(mesh.grid.node_ijs)}
        at = [key[(2 * i, 2 * j, s)] for i, j, s in coarse.grid.node_ijs]
        assert np.array_equal(coarse.grid.nodes, mesh.grid.nodes[at])
        owned = coarse.mesh.geometry.x[: len(coarse.node_grid_index), :3]
        assert np.allclose(owned, coarse.grid.nodes[coarse.node_grid_index], atol=1e-14)


def test_the_prolongation_is_bilinear_in_the_grid(pair):
    """P x_c of a field linear in (i, j, s) is that field wherever a fine dof's coarse
    neighbours are all free (P 1 = 1 there); P's rows are empty at constrained fine dofs, and
    a field living on the constrained coarse dofs alone prolongs to nothing."""
    fine, coarse, transfer = pair
    x_c, x_f, ones_c, full = coarse.create_vector(), fine.create_vector(), coarse.create_vector(), fine.create_vector()
    ones_c.set(1.0)
    transfer.P.mult(ones_c, full)
    x_c.getArray()[:] = _linear(coarse, halve=False)
    transfer.P.mult(x_c, x_f)
    rows = np.isclose(full.getArray(), 1.0)
    weights = full.getArray()
    assert np.all(weights <= 1.0 + 1e-14) and MPI.COMM_WORLD.allreduce(int(rows.sum())) > 100
    assert np.allclose(x_f.getArray()[rows], _linear(fine, halve=True)[rows], atol=1e-12)
    assert not np.any(x_f.getArray()[_constrained(fine)])
    x_c.getArray()[:] = np.where(_constrained(coarse), 1.0, 0.0)
    transfer.P.mult(x_c, x_f)
    assert x_f.norm() == 0.0
    for v in (x_c, x_f, ones_c, full):
        v.destroy()


def test_injecting_the_prolonged_field_gives_it_back(pair):
    """inject(P x_c) = x_c on the free coarse dofs (each is a fine node's own value), 0 on the
    constrained ones; the coarse model takes the fine one's IOP."""
    fine, coarse, transfer = pair
    x_c, x_f, back = coarse.create_vector(), fine.create_vector(), coarse.create_vector()
    x_c.getArray()[:] = _linear(coarse, halve=False)
    transfer.P.mult(x_c, x_f)
    fine.set_load_parameter(9.0 * MMHG_TO_MPA)
    transfer.coarse_state(x_f, back)
    free = ~_constrained(coarse)
    assert np.array_equal(back.getArray()[free], x_c.getArray()[free])
    assert not np.any(back.getArray()[~free])
    assert coarse.load_parameter == fine.load_parameter
    for v in (x_c, x_f, back):
        v.destroy()


def test_grids_that_do_not_nest_are_refused(pair):
    fine, coarse, _ = pair
    with pytest.raises(InputError, match="n_meridian / 2"):
        GridTransfer(coarse, fine)
