"""Treatments in pure numpy: Munnerlyn's PRK profile, the rigid ablation's optics, the
cross-linking field and the node columns' depth (docs/treatments.md)."""

import dataclasses

import numpy as np
import pytest

from cornea_fenicsx.analysis.clinical import anterior_state
from cornea_fenicsx.analysis.treatment import KERATOMETRIC_PER_STROMA, central_power, design_radius_mm
from cornea_fenicsx.constitutive.crosslinking import CrosslinkingParameters
from cornea_fenicsx.errors import InputError
from cornea_fenicsx.geometry.ablation import SurgeryParameters, ablate, munnerlyn_approx_um
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.columns import node_depths
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid


def two_sphere_centre_depth_mm(R1, S, D, n=1.376):
    """Munnerlyn's exact centre depth s1(h) − s2(h) of the two spheres, h = D/2."""
    R2 = (n - 1) * 1000 / ((n - 1) * 1000 / R1 + S)
    h = D / 2
    return (R1 - np.sqrt(R1**2 - h**2)) - (R2 - np.sqrt(R2**2 - h**2))


@pytest.mark.parametrize("S, D", [(-4.0, 6.5), (-1.0, 5.0), (-8.0, 6.0)])
def test_munnerlyn_centre_depth(S, D):
    profile = SurgeryParameters("prk", S, 0.0, D, 0.0).profile(7.5)
    assert abs(profile.centre_depth_mm - two_sphere_centre_depth_mm(7.5, S, D)) < 1e-12
    assert profile.depth(D / 2, 0.0) == pytest.approx(0.0, abs=1e-15)
    paraxial_um = abs(S) * D**2 / (8 * 0.376)  # t0 ≈ S D²/(8(n − 1)) ≈ S D²/3
    assert abs(paraxial_um - munnerlyn_approx_um(S, D)) < 0.01 * paraxial_um
    if S == -1.0:  # the rule of thumb S D²/3 is right to 1 um for small corrections
        assert abs(1e3 * profile.centre_depth_mm - munnerlyn_approx_um(S, D)) < 1.0


def test_profile_shapes():
    r = np.linspace(0, 5, 501)
    myopic = SurgeryParameters("prk", -4.0, 0.0, 6.5, 0.75).profile(7.5).depth(r, 0 * r)
    hyper = SurgeryParameters("prk", 2.0, 0.0, 6.5, 0.75).profile(7.5).depth(r, 0 * r)
    assert np.all(np.diff(myopic) <= 1e-15) and myopic[r >= 4.0].max() == 0.0  # deepest at the centre
    assert hyper[0] == 0.0 and 3.25 <= r[hyper.argmax()] <= 3.5 and hyper[r >= 4.0].max() == 0.0  # at the zone's edge
    assert np.all(SurgeryParameters("prk", 0.0).profile(7.5).depth(r, 0 * r) == 0.0)


@pytest.mark.parametrize("S", [-4.0, 2.0])
def test_rigid_ablation_changes_central_power_by_the_intended_diopters(S):
    """Geometry only: the ablated Table 1 cornea's mean central power (stroma index 1.376,
    designed and measured alike) changes by S within 0.1 D."""
    grid = build_grid(CorneaGeometry(), MeshParameters(40, 3, "full"))
    profile = SurgeryParameters("prk", S).profile(design_radius_mm(grid))
    nodes = ablate(grid, grid.nodes, grid.nodes, profile.depth, CorneaGeometry().anterior_z)
    before, after = central_power(grid).mean_D, central_power(dataclasses.replace(grid, nodes=nodes)).mean_D
    assert abs((after - before) / KERATOMETRIC_PER_STROMA - S) < 0.1
    # the apex column is cut by the centre depth; the limbus and posterior surface stay
    apex = (grid.node_ijs[:, 0] == 20) & (grid.node_ijs[:, 1] == 20) & (grid.node_ijs[:, 2] == 3)
    assert grid.nodes[apex, 2] - nodes[apex, 2] == pytest.approx(profile.centre_depth_mm, abs=1e-9)
    post = grid.node_ijs[:, 2] == 0
    assert np.array_equal(nodes[post], grid.nodes[post])


def test_zero_correction_leaves_the_grid():
    grid = build_grid(CorneaGeometry(), MeshParameters(12, 3, "quarter"))
    profile = SurgeryParameters("prk", 0.0).profile(7.5)
    assert np.array_equal(ablate(grid, grid.nodes, grid.nodes, profile.depth, CorneaGeometry().anterior_z), grid.nodes)


def test_whole_surface_fit_misreads_a_prk_cornea():
    """Why the central power uses a central fit: the clinical whole-cornea fit (Zernike <= 10)
    cannot follow the ablation edge (documented in docs/treatments.md)."""
    grid = build_grid(CorneaGeometry(), MeshParameters(40, 3, "full"))
    profile = SurgeryParameters("prk", -4.0).profile(design_radius_mm(grid))
    abl = dataclasses.replace(grid, nodes=ablate(grid, grid.nodes, grid.nodes, profile.depth,
                                                 CorneaGeometry().anterior_z))
    whole = anterior_state(abl, None, "full")[0].sim_k.mean_D - anterior_state(grid, None, "full")[0].sim_k.mean_D
    assert abs(whole - (-4.0 * KERATOMETRIC_PER_STROMA)) > 0.2


def test_bed_checks():
    with pytest.raises(InputError, match="residual bed"):
        ablate_default(-20.0)
    with pytest.raises(InputError, match="deeper than the cornea"):
        ablate_default(-20.0, geometry=CorneaGeometry(central_thickness_mm=0.3))


def ablate_default(S, geometry=CorneaGeometry()):
    grid = build_grid(geometry, MeshParameters(12, 3, "quarter"))
    profile = SurgeryParameters("prk", S, 0.0, 6.5, 0.75).profile(7.5)
    return ablate(grid, grid.nodes, grid.nodes, profile.depth, geometry.anterior_z)


def test_crosslinking_field():
    cxl = CrosslinkingParameters(enabled=True, zone_diameter_mm=9.0, edge_width_mm=1.0, depth_um=300.0)
    x = np.array([0.0, 3.9, 4.5, 5.1, 0.0, 0.0])
    depth = np.array([0.1, 0.1, 0.1, 0.1, 0.299, 0.301])
    w = cxl.weight(x, 0 * x, depth)
    np.testing.assert_allclose(w, [1.0, 1.0, 0.5, 0.0, 1.0, 0.0], atol=1e-12)
    assert cxl.factor("mu1", 0.0, 0.0, 0.1) == 2.0 and cxl.factor("mu1", 0.0, 0.0, 0.4) == 1.0
    exp = dataclasses.replace(cxl, profile="exponential", decay_length_um=150.0)
    assert exp.weight(0.0, 0.0, 0.15) == pytest.approx(np.exp(-1.0))
    assert not CrosslinkingParameters().active and CrosslinkingParameters().factor("k1", 1.0, 1.0, 0.0) == 1.0
    off = CrosslinkingParameters(enabled=True, centre_x_mm=0.5)
    assert not off.symmetric_about_x0 and off.symmetric_about_y0


@pytest.mark.parametrize("field, value", [("depth_um", -100.0), ("k1_factor", 0.0), ("mu2_factor", -1.0),
                                          ("profile", "linear"), ("zone_diameter_mm", 0.0)])
def test_crosslinking_parameters_refused(field, value):
    with pytest.raises(InputError) as err:
        CrosslinkingParameters(enabled=True, **{field: value})
    assert err.value.field == field


def test_column_depths_are_the_normal_distance_on_the_built_grid():
    geometry = CorneaGeometry()
    grid = build_grid(geometry, MeshParameters(8, 3, "full"))
    depth = node_depths(grid)
    s = grid.node_ijs[:, 2]
    assert np.all(depth[s == 3] == 0.0)
    top = grid.nodes[s == 3]
    thickness = geometry.thickness_along_normal(top[:, 0], top[:, 1])
    np.testing.assert_allclose(depth[s == 0], thickness, atol=1e-12)
    np.testing.assert_allclose(depth[s == 1], 2 / 3 * thickness, atol=1e-12)
