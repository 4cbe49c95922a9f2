"""The measured discretisation-error model behind `mesh.resolution = "auto"` (issue 8).

For each model that converges under refinement (ecm-only, variance-based) and each element,
the healthy Table 1 cornea (quarter, clamped) is solved on a grid of meshes (N_M, N_L) and the
apex displacement at 15 and 30 mmHg is fitted, per level, by the separable Richardson model

    u(N_M, N_L) = u* + A N_M^-p + B N_L^-q                  (least squares over all meshes)

(p, q by a grid search over [0.25, 4], u*, A, B linear) over the meshes with N_M >= 16 and
N_L >= 3 (coarser ones are pre-asymptotic: N_L = 1 alone moves the ecm-only apex by 4 %). The
resolution chooser (cornea_fenicsx/resolution.py) bounds the relative error by
(|A| N_M^-p + |B| N_L^-q) / |u*| plus the fit's largest relative residual, the larger of the
two levels, and only picks meshes at least as fine as the fitted ones.
Writes benchmarks/out/error_model_runs.csv and the fit to
src/cornea_fenicsx/analysis/error_model.json (shipped with the package; re-run this script and
commit the file when a model or element changes).

    .venv/bin/python benchmarks/error_model.py [--quick] [--fit-only]
"""

from __future__ import annotations

import argparse
import csv
import datetime
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, progress, run_cornea, warm_meshes  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
MODEL_FILE = ROOT / "src" / "cornea_fenicsx" / "analysis" / "error_model.json"
LEVELS = (15.0, 30.0)
FIT_MIN_N_MERIDIAN, FIT_MIN_N_LAYERS = 16, 3
COMMON = ['mesh.symmetry="quarter"', "loading.iop_mmHg=[5.0, 10.0, 15.0, 20.0, 25.0, 30.0]"]
# the verification matrix (docs/accuracy.md): Table 2's mu2 < 0 loses ellipticity without the
# collagen, so the ecm-only cornea does not reach 15 mmHg with it
VERIFICATION_MATRIX = ["materials.matrix.mu1_MPa=0.05", "materials.matrix.mu2_MPa=0.0"]
FULL_GRID = ([8, 16, 24, 32, 48, 64], [1, 3, 5, 7, 9])
FAMILIES = {  # (kind, element): (scene, extra overrides, (N_M values, N_L values))
    ("variance-based", "q1"): ("demos/healthy-vb.toml", [], FULL_GRID),
    ("variance-based", "q1-sri"): ("demos/healthy-vb.toml", [], FULL_GRID),
    ("ecm-only", "q1-sri"): ("demos/healthy-inflation.toml", VERIFICATION_MATRIX, FULL_GRID),
    ("ecm-only", "q2"): ("demos/healthy-inflation.toml", VERIFICATION_MATRIX, ([8, 16, 24, 32], [1, 3, 5])),
}


def run_family(kind, element, scene, extra, grid, quick):
    n_ms, n_ls = ([8, 16, 24], [1, 3]) if quick else grid
    rows = []
    for n_l in n_ls:
        for n_m in n_ms:
            overrides = COMMON + extra + [f'model.kind="{kind}"', f'model.element="{element}"',
                                          f"mesh.n_meridian={n_m}", f"mesh.n_layers={n_l}"]
            r = run_cornea(ROOT / scene, overrides, OUT / "error-model-run", timeout_s=1800)
            apex = {s["iop_mmHg"]: s["apex_displacement_mm"] for s in r["steps"]}
            row = {"kind": kind, "element": element, "n_meridian": n_m, "n_layers": n_l, "dofs": r["dofs"],
                   "status": r["status"], "wall_s": round(r["wall_s"], 2)}
            row.update({f"apex_{lv:g}_mm": apex.get(lv, float("nan")) for lv in LEVELS})
            progress(json.dumps(row))
            rows.append(row)
    return rows


def fit_level(n_m, n_l, u):
    """Least-squares (u*, A, p, B, q) of u = u* + A n_m^-p + B n_l^-q; p, q on a 0.05 grid."""
    best = None
    for p in np.arange(0.25, 4.01, 0.05):
        for q in np.arange(0.25, 4.01, 0.05):
            X = np.column_stack([np.ones_like(u), n_m**-p, n_l**-q])
            coef, *_ = np.linalg.lstsq(X, u, rcond=None)
            rms = float(np.sqrt(np.mean((X @ coef - u) ** 2)))
            if best is None or rms < best[0]:
                best = (rms, coef, p, q)
    rms, (u_star, a, b), p, q = best
    worst = float(np.max(np.abs(u_star + a * n_m**-p + b * n_l**-q - u)) / abs(u_star))
    return {"u_star_mm": float(u_star), "A_mm": float(a), "p": round(float(p), 2), "B_mm": float(b),
            "q": round(float(q), 2), "fit_rms_mm": rms, "fit_max_relative_residual": worst}


def fit(rows):
    families = {}
    for (kind, element) in FAMILIES:
        mine = [r for r in rows if r["kind"] == kind and r["element"] == element and r["status"] == "ok"
                and int(r["n_meridian"]) >= FIT_MIN_N_MERIDIAN and int(r["n_layers"]) >= FIT_MIN_N_LAYERS]
        if len(mine) < 5:
            continue
        n_m = np.array([float(r["n_meridian"]) for r in mine])
        n_l = np.array([float(r["n_layers"]) for r in mine])
        levels = {f"{lv:g}": fit_level(n_m, n_l, np.array([float(r[f"apex_{lv:g}_mm"]) for r in mine]))
                  for lv in LEVELS}
        families[f"{kind}/{element}"] = {"levels_mmHg": levels, "meshes": len(mine),
                                         "n_meridian_range": [int(n_m.min()), int(n_m.max())],
                                         "n_layers_range": [int(n_l.min()), int(n_l.max())]}
        for lv, f in levels.items():
            progress(f"{kind}/{element} @ {lv} mmHg: u* = {f['u_star_mm']:.6f} mm, "
                     f"A = {f['A_mm']:+.4g} N_M^-{f['p']}, B = {f['B_mm']:+.4g} N_L^-{f['q']}, "
                     f"largest residual {100 * f['fit_max_relative_residual']:.3f} %")
    return families


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 3 x 2 grid per family (smoke test; writes nothing to the package)")
    ap.add_argument("--fit-only", action="store_true", help="refit benchmarks/out/error_model_runs.csv")
    args = ap.parse_args(argv)
    runs_csv = OUT / ("error_model_runs_quick.csv" if args.quick else "error_model_runs.csv")
    if args.fit_only:
        rows = list(csv.DictReader(runs_csv.open()))
    else:
        warm_meshes([(str(ROOT / s), m, n, "quarter") for s, _, g in FAMILIES.values() for m in g[0] for n in g[1]])
        rows = [r for (k, e), (s, x, g) in FAMILIES.items() for r in run_family(k, e, s, x, g, args.quick)]
        OUT.mkdir(parents=True, exist_ok=True)
        with runs_csv.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    families = fit(rows)
    if args.quick:
        return
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    doc = {"what": "apex-displacement discretisation error, u = u* + A N_M^-p + B N_L^-q per IOP level",
           "scene": "Table 1 cornea, quarter, clamped limbus; ecm-only with mu1 = 0.05, mu2 = 0 MPa",
           "made_by": "benchmarks/error_model.py", "commit": commit,
           "date": datetime.date.today().isoformat(), "families": families}
    tmp = MODEL_FILE.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(MODEL_FILE)
    print(f"wrote {MODEL_FILE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
