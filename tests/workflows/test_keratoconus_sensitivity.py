"""demos/keratoconus_sensitivity.py (issue 19) on a coarse mesh (N_M = 10, half, 15 mmHg): the
radius sweep runs through the study's machinery (cases, cached runs, CSV, bar chart), and a
larger cone softens both models and makes VB thin faster than CM.

Measured at N_M = 10 (R 1.5 -> 3.5 mm): apex CM 0.1266 -> 0.1665 mm, VB 0.1405 -> 0.1844 mm;
CM - VB largest local thinning +2.08 -> -0.10 um (at N_M = 26: +0.74 -> -3.93 um). The CM/VB
apex ratio is not asserted: at N_M = 10 CM's shape factor makes it 0.90 and flat in R
(0.9012, 0.9007, 0.9029), while at N_M = 26 it falls 1.040 -> 1.006."""

import sys
from pathlib import Path

import pytest
from mpi4py import MPI

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "demos"))
import keratoconus_sensitivity as ks  # noqa: E402


@pytest.fixture
def study(tmp_path):
    outdir = Path(MPI.COMM_WORLD.bcast(str(tmp_path), root=0))  # one directory for every rank
    runner = ks.Runner(outdir, n_base=10)
    return runner, ks.study_rows(runner, ("radius",)), outdir


def test_larger_cone_softens_both_models_and_thins_vb_more(study):
    runner, rows, outdir = study
    by = {r["value"]: r for r in rows if r["group"] == "radius"}
    base = rows[0]
    assert [r["case"] for r in rows][0] == "baseline" and sorted(by) == [1.5, 2.0, 3.0, 3.5]
    radii = [1.5, 2.0, 2.5, 3.0, 3.5]
    series = [by.get(r, base) for r in radii]
    for model in ("cm", "vb"):
        apex = [r[f"{model}_apex_mm"] for r in series]
        assert all(b > a for a, b in zip(apex, apex[1:])), (model, apex)
        assert apex[-1] > 1.2 * apex[0], (model, apex)  # measured +31 % for both
        thin = [r[f"{model}_thinning_um"] for r in series]
        assert all(b > a for a, b in zip(thin, thin[1:])), (model, thin)
    gap = [r["cm_minus_vb_thinning_um"] for r in series]
    assert gap[0] - gap[-1] > 1.0, gap  # measured 2.18 um
    assert all(r["healthy_cm_over_vb"] == pytest.approx(base["healthy_cm_over_vb"], rel=1e-12) for r in series)
    if MPI.COMM_WORLD.rank == 0:  # the study's outputs from these rows
        ks.write_csv(outdir / "s.csv", rows)
        ks.plot_bars(outdir / "s.png", rows)
        lines = (outdir / "s.csv").read_text().splitlines()
        assert len(lines) == 1 + len(rows) and lines[0].startswith("case,group,value,cm_apex_mm")
        assert (outdir / "s.png").stat().st_size > 10_000
    # a second runner on the same directory solves nothing: every run is cached
    again = ks.Runner(outdir, n_base=10)
    assert again.solve("CM", ["damage.radius_mm=1.5"]) == runner.solve("CM", ["damage.radius_mm=1.5"])
