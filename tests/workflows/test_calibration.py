"""Calibration: the inverse crime — data made by the model with known parameters plus noise
are fitted back within the reported confidence intervals."""

import numpy as np
from mpi4py import MPI

from cornea_fenicsx.workflows.calibration import CurveData, CurveModel, calibrate
from cornea_fenicsx.workflows.scene_io import load_scene

OVERRIDES = ["mesh.n_meridian=8", "mesh.symmetry=\"full\"", "loading.iop_mmHg=[5.0, 10.0, 15.0, 20.0, 25.0, 30.0]"]


def test_inverse_crime_recovers_parameters_within_confidence_intervals():
    scene = load_scene("demos/healthy-inflation.toml", OVERRIDES)
    truth = {"materials.collagen.k1_MPa": 2.3, "materials.crosslink.epsilon_MPa": 0.014}
    levels = scene.loading.levels()
    curve = CurveModel(scene, levels, MPI.COMM_WORLD)
    try:
        clean = curve.apex(truth)
    finally:
        curve.close()
    sd = 2e-4
    noise = np.random.default_rng(7).normal(0.0, sd, len(levels))
    data = CurveData(np.array(levels), clean + noise, np.full(len(levels), sd))
    result = calibrate(scene, data, ["k1", "epsilon"], MPI.COMM_WORLD)
    for key, value in truth.items():
        lo, hi = result.ci95[key]
        assert lo < value < hi, (key, value, result.ci95[key])
        assert abs(result.fitted[key] - value) < 0.2 * value
    assert np.sqrt(np.mean(result.residuals**2)) < 3 * sd
    # the fit ran on the cheapest symmetric model, which gives the scene's answer
    assert result.evaluations > 2
