"""Cross-linking in the model (fem/crosslinking.py): a zero treatment is the untreated model, a
treatment of the whole cornea by s is the scene with k1, epsilon, mu1, mu2 scaled by s (never
K), the per-truss factors and the depth field. Serial and mpirun -n 2."""

import numpy as np
import pytest

from cornea_fenicsx.workflows.factories import build_model, make_solver
from cornea_fenicsx.workflows.scene import Scene
from cornea_fenicsx.workflows.schema import build

BASE = {"mesh": {"n_meridian": 8, "n_layers": 3, "symmetry": "quarter"}, "loading": {"iop_mmHg": [7.5, 15.0]}}
WHOLE = {"enabled": True, "zone_diameter_mm": 10.6, "edge_width_mm": 0.0, "depth_um": 2000.0}


def factors(s):
    return {"k1_factor": s, "epsilon_factor": s, "mu1_factor": s, "mu2_factor": s}


def apex(table, comm):
    from cornea_fenicsx.solvers.stepping import ramp

    scene = build(Scene, table)
    model = build_model(scene, comm)
    solver = make_solver(scene, model)
    try:
        ramp(scene.loading.levels(), model.set_iop_mmHg, solver)
        return model.apex_displacement_mm()
    finally:
        solver.close()
        model.close()


@pytest.mark.parametrize("kind", ["coupled", "variance-based"])
def test_zero_treatment_is_the_untreated_model(kind, comm):
    table = {**BASE, "model": {"kind": kind}}
    untreated = apex(table, comm)
    zero = apex({**table, "crosslinking": {"enabled": True, **factors(1.0)}}, comm)
    assert abs(zero - untreated) <= 1e-12 * abs(untreated)


@pytest.mark.parametrize("kind", ["coupled", "variance-based"])
def test_whole_cornea_stiffening_is_the_scaled_scene(kind, comm):
    s = 1.7
    table = {**BASE, "model": {"kind": kind}}
    treated = apex({**table, "crosslinking": {**WHOLE, **factors(s)}}, comm)
    m = build(Scene, table).materials
    scaled = apex({**table, "materials": {
        "collagen": {"k1_MPa": m.collagen.k1_MPa * s}, "crosslink": {"epsilon_MPa": m.crosslink.epsilon_MPa * s},
        "matrix": {"mu1_MPa": m.matrix.mu1_MPa * s, "mu2_MPa": m.matrix.mu2_MPa * s},  # never K
        "vb_fibres": {"k1_MPa": m.vb_fibres.k1_MPa * s}}}, comm)
    assert abs(treated - scaled) <= 1e-10 * abs(scaled)
    assert treated < apex(table, comm)


def test_truss_factors_and_depth(comm):
    from cornea_fenicsx.fem.crosslinking import depth_function, truss_factors
    from cornea_fenicsx.geometry.columns import node_depths
    from cornea_fenicsx.microstructure.trusswork import COLLAGEN

    scene = build(Scene, {**BASE, "crosslinking": {"enabled": True, "k1_factor": 3.0, "epsilon_factor": 5.0,
                                                   "depth_um": 300.0, "edge_width_mm": 0.0}})
    model = build_model(scene, comm)
    try:
        grid, tw = model.cmesh.grid, model.trusswork
        f = truss_factors(scene.crosslinking, grid, tw)
        depth = node_depths(grid)[tw.nodes].mean(axis=1)
        mid = tw.midpoints(grid.nodes)
        inside = (depth <= 0.3) & (np.hypot(mid[:, 0], mid[:, 1]) <= 4.5)
        collagen = tw.kind == COLLAGEN
        np.testing.assert_array_equal(f, np.where(inside, np.where(collagen, 3.0, 5.0), 1.0))
        assert inside.any() and (~inside).any()
        d = depth_function(model.cmesh)  # nodal values are the columns' depths
        x = d.function_space.tabulate_dof_coordinates()
        nodes = grid.nodes
        idx = [int(np.argmin(np.linalg.norm(nodes - p, axis=1))) for p in x]
        np.testing.assert_allclose(d.x.array, node_depths(grid)[idx], atol=1e-12)
    finally:
        model.close()
