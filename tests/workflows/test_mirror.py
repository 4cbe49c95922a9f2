"""A reduced model's results cover the whole cornea: its mirrored displacement equals a
full-model solve at every node, and so do the clinical numbers (issue 15, part 1)."""

import json

import numpy as np
import pytest
from mpi4py import MPI

from cornea_fenicsx.workflows import commands

COARSE = ["mesh.n_meridian=12", "loading.iop_mmHg=[7.5, 15.0]", "output.fields=false", "output.plots=false"]
CASES = [("demos/healthy-inflation.toml", "quarter"), ("demos/keratoconus.toml", "half")]


def _run(scene, symmetry, outdir, extra=()):
    commands.run(scene, COARSE + [f'mesh.symmetry="{symmetry}"', *extra], outdir, None, True, MPI.COMM_WORLD)
    MPI.COMM_WORLD.barrier()
    return np.load(outdir / "solution.npz"), json.loads((outdir / "summary.json").read_text())


def _powers(report):
    """Every dioptric number of a clinical report, flattened (Sim-K, Kmax, apical, cone)."""
    out = {}

    def walk(prefix, node):
        if isinstance(node, dict):
            for key, value in node.items():
                walk(f"{prefix}.{key}", value)
        elif isinstance(node, float) and prefix.endswith("_D"):
            out[prefix] = node

    walk("", report)
    return out


@pytest.mark.parametrize("scene, part", CASES)
def test_mirrored_part_equals_the_full_model(scene, part, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(part) if MPI.COMM_WORLD.rank == 0 else None
    tmp = MPI.COMM_WORLD.bcast(tmp)
    full, full_summary = _run(scene, "full", tmp / "full")
    reduced, summary = _run(scene, part, tmp / part)
    assert summary["solved_part"] == part and summary["mirrored"]
    assert str(reduced["solved_part"]) == part and str(full["solved_part"]) == "full"
    np.testing.assert_array_equal(reduced["node_grid_index"], full["node_grid_index"])
    assert reduced["displacement"].shape == full["displacement"].shape
    np.testing.assert_allclose(reduced["displacement"], full["displacement"], rtol=0, atol=1e-10)
    a, b = _powers(summary["clinical"]), _powers(full_summary["clinical"])
    assert a.keys() == b.keys() and len(a) >= 8
    for key in a:
        assert a[key] == pytest.approx(b[key], abs=1e-8), key


def test_mirror_false_writes_only_the_part(tmp_path_factory):
    tmp = MPI.COMM_WORLD.bcast(tmp_path_factory.mktemp("part") if MPI.COMM_WORLD.rank == 0 else None)
    sol, summary = _run("demos/healthy-inflation.toml", "quarter", tmp / "q",
                        ["output.mirror=false", "output.clinical=false"])
    assert not summary["mirrored"] and summary["solved_part"] == "quarter"
    assert sol["displacement"].shape[1] == 7 * 7 * 4  # (N_M/2 + 1)^2 (N_L + 1) nodes
    assert sol["node_grid_index"][:, :2].min() == 6
