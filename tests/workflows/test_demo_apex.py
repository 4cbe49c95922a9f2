"""Every demo scene gives the apex displacements recorded before the restructuring of issue 14
(tests/data/demo_apex.json, written at commit 204d9c9 by `cornea run` with the outputs off), to
1e-12 mm at every level: the new layout changed no arithmetic. They were recorded with a
Jacobian at every Newton iteration, so that is how they are run; the default reuse of the
Jacobian (a different path to the same equilibrium, ||R|| <= 1e-12 N) is checked to 1e-10 mm."""

import json
from pathlib import Path

import pytest
from mpi4py import MPI

from cornea_fenicsx.workflows import commands

ROOT = Path(__file__).resolve().parents[2]
RECORDED = json.loads((ROOT / "tests" / "data" / "demo_apex.json").read_text())
NO_OUTPUTS = ["output.fields=false", "output.plots=false", "output.clinical=false"]
EVERY_ITERATION = ["solver.newton.jacobian_reuse=0"]  # the recorded runs' Newton (no effect on DR)
# the demos also run with the default jacobian_reuse
REUSE_CHECKED = {"healthy-inflation.toml", "keratoconus.toml"}


# `cornea treat` demos (docs/treatments.md; `cornea run` refuses [surgery]): tests/workflows/test_treat.py
TREAT_DEMOS = {"keratoconus-cxl.toml", "prk-myopia.toml"}


def test_every_demo_is_recorded():
    assert sorted(RECORDED) == sorted(p.name for p in (ROOT / "demos").glob("*.toml") if p.name not in TREAT_DEMOS)


@pytest.mark.serial  # the partition changes the round-off, not the answer (cli tests: serial = MPI)
@pytest.mark.parametrize("name", sorted(RECORDED))
def test_demo_apex_displacements_unchanged(name, tmp_path):
    expected = RECORDED[name]
    part = [f'mesh.symmetry="{expected["symmetry"]}"']  # the part recorded (demos may say "auto")
    runs = {"every iteration": (EVERY_ITERATION, 1e-12)}
    if name in REUSE_CHECKED:
        runs["reused"] = ([], 1e-10)
    for label, (extra, tolerance) in runs.items():
        summary, _ = commands.run(ROOT / "demos" / name, NO_OUTPUTS + part + extra, tmp_path / label, None,
                                  True, MPI.COMM_WORLD)
        assert [s["iop_mmHg"] for s in summary["steps"]] == expected["iop_mmHg"]
        apex = [s["apex_displacement_mm"] for s in summary["steps"]]
        assert apex == pytest.approx(expected["apex_displacement_mm"], abs=tolerance, rel=0), label
