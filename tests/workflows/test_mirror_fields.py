"""The VTX displacement of a reduced model is written on a dolfinx mesh of the whole cornea,
equal to the full model's displacement at every node (serial and under MPI)."""

import numpy as np
from mpi4py import MPI

from cornea_fenicsx.geometry import CorneaGeometry
from cornea_fenicsx.results.fields import FieldWriter
from cornea_fenicsx.results.mirror import whole_grid
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp


def _solve(model):
    with NewtonSolver(model) as solver:
        ramp([5.0, 10.0], model.set_iop_mmHg, solver)
    return model.gather_displacement()


def _in_grid_order(function, node_of_dof, n_nodes, comm):
    """A vertex Function's values in grid order, on every rank."""
    n_owned = function.function_space.dofmap.index_map.size_local
    parts = comm.allgather((node_of_dof[:n_owned], function.x.array.reshape(-1, 3)[:n_owned].copy()))
    out = np.full((n_nodes, 3), np.nan)
    for ids, values in parts:
        out[ids] = values
    return out


def test_the_whole_cornea_field_equals_the_full_model(small_model, tmp_path_factory):
    comm = MPI.COMM_WORLD
    tmp = comm.bcast(tmp_path_factory.mktemp("fields") if comm.rank == 0 else None)
    full = small_model(n_meridian=8)
    quarter = small_model(n_meridian=8, symmetry="quarter")
    u_full = comm.bcast(_solve(full))
    u_part = _solve(quarter)
    whole = whole_grid(CorneaGeometry(), quarter.cmesh.grid)
    writer = FieldWriter(quarter, tmp, True, whole=(CorneaGeometry(), whole))
    try:
        writer.write(10.0, u_part)
        shown = _in_grid_order(writer.whole.u, writer.whole.node_of_dof, len(whole.nodes), comm)
        # the whole cornea's mesh (made without gmsh) has the grid's nodes where its dofs say
        V = writer.whole.u.function_space
        np.testing.assert_allclose(V.tabulate_dof_coordinates(), whole.nodes[writer.whole.node_of_dof],
                                   rtol=0, atol=1e-12)
    finally:
        writer.close()
    assert not np.isnan(shown).any()
    np.testing.assert_allclose(shown, u_full, rtol=0, atol=1e-10)
    assert (tmp / "fields" / "displacement.bp").is_dir()
