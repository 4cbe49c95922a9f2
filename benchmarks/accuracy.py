"""Accuracy benchmark: the tables of docs/accuracy.md (prints + CSV under benchmarks/out/).

Sections (--only shell,linear,unitcell,richardson; default all):

  shell       ecm-only spherical cap (R_o = 7.5, t = 2 mm, 'roller' limbus, quarter) against the
              analytic thick sphere (cornea_fenicsx.analysis.verification), Newton to 0.64 of the
              inflation curve's pressure maximum, for q1 / q1-sri / q2 and K/mu = 100, 5e4,
              meshes (N_M, N_L) = (6 N_L, N_L), N_L = 1, 3, 5 (7 with --fine): relative error of
              the apex (outer radial) displacement and observed orders, h = t / N_L.
  linear      the same meshes, the problem linearised at u = 0 (one LU solve) against Lame:
              locking without any nonlinear-solver effect.
  unitcell    the odd unit cell in planar equibiaxial tension (Fig. 4B), f = 0.5, 1, 2.
  richardson  the Table 1 cornea (quarter, clamped) at 15 and 30 mmHg on (8 N_L, N_L),
              N_L = 3, 5, 7 (9 with --fine): ecm-only with the verification matrix (mu1 = 0.05,
              mu2 = 0, K = 5; q1 and q1-sri) and the coupled model (Table 2; constant f-bar
              along this family), plus the coupled model at N_L = 3, N_M = 14, 26, 38 (f-bar
              falls). Generalised Richardson extrapolation: u = u* + C h^q from three meshes.

    .venv/bin/python benchmarks/accuracy.py [--only shell,linear] [--fine]

Serial (the meshes are small; run it alone on a quiet machine for meaningful times).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py / dolfinx)
from mpi4py import MPI

from cornea_fenicsx.constitutive.materials import Materials
from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters, build_grid, shape_factors
from cornea_fenicsx.constitutive.mooney_rivlin import MooneyRivlinMatrix
from cornea_fenicsx.fem.mesh import create
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.fem.parameters import ModelParameters
from cornea_fenicsx.solvers.newton_options import NewtonOptions
from cornea_fenicsx.solvers.newton import NewtonSolver
from cornea_fenicsx.solvers.stepping import LoadSteppingFailure, ramp
from cornea_fenicsx.microstructure.unit_cell import equibiaxial_response
from cornea_fenicsx.analysis.verification import ThickSphere, linear_apex_response, observed_order, richardson, solve_pressures, spherical_cap_model

OUT = Path(__file__).resolve().parent / "out"
R_O, T = 7.5, 2.0
MATERIALS = {"K/mu=100": (0.05, 0.0, 5.0), "K/mu=5e4": (1e-4, 0.0, 5.0)}
ELEMENTS = ("q1", "q1-sri", "q2")


def write_csv(name, rows):
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / name, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"  -> {OUT / name}")


def shell(fine):
    layers = (1, 3, 5, 7) if fine else (1, 3, 5)
    rows = []
    for label, (mu1, mu2, K) in MATERIALS.items():
        sphere = ThickSphere(R_O - T, R_O, mu1, mu2, K)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lam = np.linspace(1.01, 1.6, 60)
            p_max = float(np.nanmax(sphere.pressure(lam)))
        p = 0.64 * p_max
        exact = sphere.outer_displacement(p)
        print(f"\nshell {label}: p_max = {p_max:.4g} MPa, p = {p:.4g} MPa, exact u_o = {exact:.6f} mm "
              f"(Lame {sphere.linear_outer_displacement(p):.6f})")
        print(f"  {'element':8s} {'N_M x N_L':9s} {'u_apex':>10s} {'rel.err':>10s} {'order':>6s} {'Newton':>6s} {'s':>6s}")
        for el in ELEMENTS:
            errs, hs = [], []
            for n_l in layers:
                if el == "q2" and label == "K/mu=5e4" and n_l > 3:
                    continue  # Newton fails already on the coarse meshes (docs/accuracy.md)
                t0 = time.perf_counter()
                model = spherical_cap_model(6 * n_l, n_l, el, MooneyRivlinMatrix(mu1, mu2, K))
                try:
                    u, its = solve_pressures(model, [0.25 * p, 0.5 * p, 0.75 * p, p],
                                             max_substeps=12 if el == "q2" and label == "K/mu=5e4" else 64)
                    u, err = float(u[-1]), float((u[-1] - exact) / exact)
                except LoadSteppingFailure as fail:
                    u, err, its = float("nan"), float("nan"), -1
                    print(f"  {el:8s} {6 * n_l:3d} x {n_l:<3d}  no convergence ({fail.iop_reached / p:.2f} p reached)")
                wall = time.perf_counter() - t0
                order = ""
                if np.isfinite(err):
                    if errs:
                        order = f"{observed_order([hs[-1], T / n_l], [errs[-1], err])[0]:.2f}"
                    errs.append(err)
                    hs.append(T / n_l)
                    print(f"  {el:8s} {6 * n_l:3d} x {n_l:<3d}  {u:10.6f} {err:+10.3e} {order:>6s} {its:6d} {wall:6.1f}")
                rows.append({"material": label, "element": el, "n_meridian": 6 * n_l, "n_layers": n_l,
                             "h_mm": T / n_l, "pressure_MPa": p, "u_exact_mm": exact, "u_apex_mm": u,
                             "rel_error": err, "observed_order": order, "newton_iterations": its,
                             "wall_s": round(wall, 2)})
    write_csv("accuracy_shell.csv", rows)


def linear(fine):
    layers = (1, 3, 5, 7) if fine else (1, 3, 5)
    rows = []
    for label, (mu1, mu2, K) in MATERIALS.items():
        lame = ThickSphere(R_O - T, R_O, mu1, mu2, K).linear_outer_displacement(1.0)
        print(f"\nlinear response {label}: Lame u_o / p = {lame:.6g} mm/MPa")
        for el in ELEMENTS:
            errs = []
            for n_l in layers:
                model = spherical_cap_model(6 * n_l, n_l, el, MooneyRivlinMatrix(mu1, mu2, K))
                err = linear_apex_response(model, 1e-6 * mu1) / lame - 1
                order = f"{observed_order([T / (n_l - 2), T / n_l], [errs[-1], err])[0]:.2f}" if errs else ""
                errs.append(err)
                print(f"  {el:8s} {6 * n_l:3d} x {n_l:<3d}  rel.err {err:+10.3e} {order:>6s}")
                rows.append({"material": label, "element": el, "n_meridian": 6 * n_l, "n_layers": n_l,
                             "h_mm": T / n_l, "rel_error": err, "observed_order": order})
    write_csv("accuracy_linear.csv", rows)


def unitcell(_fine):
    stretches = np.round(np.arange(1.0, 1.0401, 0.005), 4)
    rows = []
    for thickness in ("fixed", "free"):
        print(f"\nunit cell, thickness {thickness}: lateral facet force (N), facet area 1 mm^2")
        print("  stretch " + " ".join(f"{'f=' + str(f):>12s}" for f in (0.5, 1.0, 2.0)) + "   (body diagonals' share)")
        res = {f: equibiaxial_response(f, stretches, thickness=thickness) for f in (0.5, 1.0, 2.0)}
        for k, lam in enumerate(stretches):
            print(f"  {lam:7.3f} " + " ".join(f"{res[f].force_N[k]:12.5f}" for f in res)
                  + "   " + " ".join(f"{res[f].body_diagonal_N[k]:+.5f}" for f in res))
            for f, r in res.items():
                rows.append({"thickness": thickness, "f": f, "stretch": lam, "force_N": r.force_N[k],
                             "ecm_N": r.ecm_N[k], "collagen_N": r.collagen_N[k],
                             "crosslink_in_plane_N": r.crosslink_N[k], "body_diagonal_N": r.body_diagonal_N[k],
                             "body_diagonal_stretch": r.body_diagonal_stretch[k],
                             "thickness_stretch": r.thickness_stretch[k]})
    write_csv("accuracy_unit_cell.csv", rows)


def _cornea_apex(n_m, n_l, kind, element, matrix=None, levels=(7.5, 15.0, 22.5, 30.0)):
    cm = create(CorneaGeometry(), MeshParameters(n_m, n_l, "quarter"))
    mats = Materials() if matrix is None else Materials(matrix=matrix)
    model = CorneaModel(cm, mats, ModelParameters(kind, element))
    out = {}
    ramp(list(levels), model.set_iop_mmHg, NewtonSolver(model, NewtonOptions(rtol=1e-9, atol=1e-11)),
         on_level=lambda rec: out.__setitem__(rec.iop_mmHg, model.apex_displacement_mm()))
    return out


def _fbar(n_m, n_l):
    g = build_grid(CorneaGeometry(), MeshParameters(n_m, n_l, "full"))
    return float(shape_factors(g.nodes, g.hexes).mean())


def richardson_section(fine):
    layers = (3, 5, 7, 9) if fine else (3, 5, 7)
    verif = MooneyRivlinMatrix(0.05, 0.0, 5.0)
    families = [("ecm-only q1 (verif. matrix)", "ecm-only", "q1", verif, [(8 * n, n) for n in layers]),
                ("ecm-only q1-sri (verif. matrix)", "ecm-only", "q1-sri", verif, [(8 * n, n) for n in layers]),
                ("coupled q1, N_M = 8 N_L", "coupled", "q1", None, [(8 * n, n) for n in layers]),
                ("coupled q1-sri, N_M = 8 N_L", "coupled", "q1-sri", None, [(8 * n, n) for n in layers]),
                ("coupled q1, N_L = 3", "coupled", "q1", None, [(14, 3), (26, 3), (38, 3)])]
    rows = []
    for name, kind, el, mat, meshes in families:
        print(f"\n{name}")
        res, hs = [], []
        for n_m, n_l in meshes:
            t0 = time.perf_counter()
            res.append(_cornea_apex(n_m, n_l, kind, el, mat))
            # h: through-thickness spacing for the N_M = 8 N_L family, in-plane for N_L = 3
            hs.append(1.0 / n_l if name.endswith("8 N_L") or kind == "ecm-only" else 1.0 / n_m)
            print(f"  ({n_m:3d}, {n_l}) f-bar {_fbar(n_m, n_l):5.3f}  apex 15 mmHg {res[-1][15.0]:.6f}  "
                  f"30 mmHg {res[-1][30.0]:.6f}  ({time.perf_counter() - t0:.1f} s)")
        for iop in (15.0, 30.0):
            u = [r[iop] for r in res]
            for start in range(len(u) - 2):
                sl = slice(start, start + 3)
                try:
                    u_star, q, _ = richardson(hs[sl], u[sl])
                    verdict = f"u* = {u_star:.6f}, order {q:.2f}, finest error {(u[sl][-1] - u_star) / u_star:+.2e}"
                except ValueError as err:
                    u_star, q, verdict = float("nan"), float("nan"), f"no asymptotic range ({err})"
                print(f"  {iop:4.0f} mmHg meshes {meshes[sl]}: {verdict}")
                rows.append({"family": name, "iop_mmHg": iop, "meshes": str(meshes[sl]), "u": str(u[sl]),
                             "u_star": u_star, "order": q})
    write_csv("accuracy_richardson.csv", rows)


SECTIONS = {"shell": shell, "linear": linear, "unitcell": unitcell, "richardson": richardson_section}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections")
    ap.add_argument("--fine", action="store_true", help="add the next mesh of every family")
    args = ap.parse_args(argv)
    if MPI.COMM_WORLD.size > 1:
        sys.exit("run benchmarks/accuracy.py serially")
    for name in args.only.split(","):
        t0 = time.perf_counter()
        SECTIONS[name](args.fine)
        print(f"[{name}: {time.perf_counter() - t0:.0f} s]")


if __name__ == "__main__":
    main()
