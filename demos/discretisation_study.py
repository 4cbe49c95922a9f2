"""Paper Fig. 5: how the discretisation (N_L, N_M) changes the coupled model's IOP-apex curve.

A: N_L = 3, N_M = 14, 20, 26, 32, 38. Raising N_M lowers the mean shape factor f-bar
   (mesh.mesh_report / grid.shape_factors) and softens the cornea.
B: (N_L, N_M) sets of about equal f-bar: (3, 26), (5, 44), (7, 60) (the even N_M nearest to
   f-bar(3, 26) = 1.926, even so that the quarter model applies; the real-valued N_M of exact
   equality is printed), and the exactly equal set (3, 12), (5, 20), (7, 28) (f-bar = 4.17:
   f-bar depends on N_M / N_L only, to 0.1 %).

Table 1 geometry, Table 2 materials, clamped limbus, Newton, the quarter model (it gives the
full model's answer: tests/fem/test_newton_model.py). Writes into docs/figures/ (or --out):
fig5a_n_meridian.png, fig5b_equal_fbar.png and discretisation_study.csv
(set, n_layers, n_meridian, mean_shape_factor, iop_mmHg, apex_displacement_mm).

    .venv/bin/python demos/discretisation_study.py [--out DIR] [--quick]

About 5 minutes serially on a quiet 2-core machine (the (7, 60) mesh is most of it).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

import cornea_fenicsx  # noqa: F401
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid
from cornea_fenicsx.fem.mesh import create, mesh_report
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.fem.parameters import ModelParameters
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import ramp

ROOT = Path(__file__).resolve().parents[1]
LEVELS = [2.5 * k for k in range(1, 13)]  # 2.5 .. 30 mmHg


def mean_shape_factor(n_m: int, n_l: int, geometry=CorneaGeometry()) -> float:
    grid = build_grid(geometry, MeshParameters(n_m, n_l, "full"))
    return mesh_report(grid, geometry)["mean_shape_factor"]


def matching_n_meridian(target: float, n_l: int, even: bool = True) -> tuple[int, float]:
    """The N_M (even if asked) whose f-bar is nearest to target at N_L = n_l, and the real N_M
    of exact equality (linear interpolation of f-bar in 1/N_M between neighbours)."""
    c = mean_shape_factor(26, 3) * 26 / 3  # f-bar ~ c N_L / N_M
    guess = max(2, int(round(c * n_l / target)))
    cands = range(max(2, guess - 8), guess + 9)
    fb = {n: mean_shape_factor(n, n_l) for n in cands}
    pick = min((n for n in fb if not even or n % 2 == 0), key=lambda n: abs(fb[n] - target))
    lo = max(n for n in fb if fb[n] >= target)
    hi = lo + 1
    w = (fb[lo] - target) / (fb[lo] - fb[hi])
    exact = 1.0 / (1.0 / lo + w * (1.0 / hi - 1.0 / lo))
    return pick, exact


def apex_curve(n_m: int, n_l: int) -> np.ndarray:
    cm = create(CorneaGeometry(), MeshParameters(n_m, n_l, "quarter"))
    model = CorneaModel(cm, params=ModelParameters("coupled"))
    out = []
    ramp(LEVELS, model.set_iop_mmHg, NewtonSolver(model), on_level=lambda rec: out.append(model.apex_displacement_mm()))
    return np.array(out)


def plot(path, curves, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    for label, apex, style in curves:
        ax.plot(np.r_[0.0, apex], np.r_[0.0, LEVELS], style, label=label, ms=3)
    ax.set_xlabel("apex displacement (mm)")
    ax.set_ylabel("IOP (mmHg)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    ap.add_argument("--quick", action="store_true", help="A only, and B's small set")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, t_all = [], time.perf_counter()

    def run(set_name, n_m, n_l):
        t0 = time.perf_counter()
        fb = mean_shape_factor(n_m, n_l)
        apex = apex_curve(n_m, n_l)
        print(f"  {set_name:10s} N_L={n_l} N_M={n_m:3d}  f-bar {fb:6.3f}  apex at 15 mmHg {apex[5]:.5f} mm, "
              f"at 30 mmHg {apex[-1]:.5f} mm  ({time.perf_counter() - t0:.0f} s)", flush=True)
        rows.extend({"set": set_name, "n_layers": n_l, "n_meridian": n_m, "mean_shape_factor": round(fb, 5),
                     "iop_mmHg": iop, "apex_displacement_mm": round(float(a), 7)} for iop, a in zip(LEVELS, apex))
        return fb, apex

    print("Fig. 5A: N_L = 3")
    curves_a = []
    for n_m in (14, 20, 26, 32, 38):
        fb, apex = run("A", n_m, 3)
        curves_a.append((f"N_M={n_m}, f-bar={fb:.2f}", apex, "o-"))
    plot(args.out / "fig5a_n_meridian.png", curves_a, "N_L = 3: f-bar falls, the cornea softens")

    target = mean_shape_factor(26, 3)
    sets = [("B f=4.17", [(12, 3), (20, 5), (28, 7)], "--")]
    if not args.quick:
        pairs = [(26, 3)]
        for n_l in (5, 7):
            pick, exact = matching_n_meridian(target, n_l)
            print(f"  f-bar({n_l}, N_M) = f-bar(3, 26) = {target:.3f} at N_M = {exact:.1f}; even nearest: {pick}")
            pairs.append((pick, n_l))
        sets.insert(0, ("B f=1.93", pairs, "o-"))
    print("Fig. 5B: about equal f-bar")
    curves_b = []
    for name, pairs, style in sets:
        for n_m, n_l in pairs:
            fb, apex = run(name, n_m, n_l)
            curves_b.append((f"N_L={n_l}, N_M={n_m}, f-bar={fb:.2f}", apex, style))
    plot(args.out / "fig5b_equal_fbar.png", curves_b, "about equal f-bar: nearly the same curve")

    with open(args.out / "discretisation_study.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {args.out}/fig5a_n_meridian.png, fig5b_equal_fbar.png, discretisation_study.csv "
          f"({time.perf_counter() - t_all:.0f} s)")


if __name__ == "__main__":
    main()
