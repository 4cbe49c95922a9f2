"""The truss tangent added into the Jacobian directly (large meshes: no separate COO matrix)
equals the COO path's, Dirichlet rows and columns included, serially and under MPI."""

import numpy as np
import pytest


@pytest.mark.parametrize("limbus", ["clamped", "pinned"])
def test_direct_insertion_gives_the_coo_jacobian(small_model, limbus):
    model = small_model(n_meridian=8, symmetry="quarter", limbus=limbus)
    assert not model.trusses.insert_directly  # a small mesh takes the COO path
    model.set_iop_mmHg(10.0)
    x = model.create_vector()
    model.state.copy(x)
    x.array[:] += 1e-3 * np.sin(np.arange(len(x.array)))  # a state where every truss is loaded
    jacobians = []
    for direct in (False, True):
        model.trusses.insert_directly = direct
        J = model.create_matrix()
        model.jacobian(x, J)
        jacobians.append(J)
    difference = jacobians[0].copy()
    difference.axpy(-1.0, jacobians[1])
    scale = jacobians[0].norm()
    assert difference.norm() <= 1e-13 * scale
    for J in (*jacobians, difference):
        J.destroy()
    x.destroy()


@pytest.mark.parametrize("direct", [False, True])
def test_the_tangent_evaluated_in_chunks_is_the_whole_one(small_model, monkeypatch, direct):
    """Chunks of 7 trusses (so each law's last chunk is partial) give the Jacobian of one chunk."""
    from cornea_fenicsx.fem import truss_assembly

    model = small_model(n_meridian=8, symmetry="quarter", limbus="clamped")
    model.set_iop_mmHg(10.0)
    x = model.create_vector()
    model.state.copy(x)
    x.array[:] += 1e-3 * np.cos(np.arange(len(x.array)))
    model.trusses.insert_directly = direct
    n_trusses = len(model.trusses.L)
    jacobians = []
    for chunk in (n_trusses, 7):
        monkeypatch.setattr(truss_assembly, "TANGENT_CHUNK", chunk)
        J = model.create_matrix()
        model.jacobian(x, J)
        jacobians.append(J)
    assert n_trusses > 7 * 10
    difference = jacobians[0].copy()
    difference.axpy(-1.0, jacobians[1])
    assert difference.norm() <= 1e-14 * jacobians[0].norm()
    for J in (*jacobians, difference):
        J.destroy()
    x.destroy()
