"""GMRES + GAMG tuned for the cornea's tangent (issue 17 part 2): one `cornea run` per set of
PETSc options, healthy quarter model, one level to 15 mmHg, outputs off.

Each configuration adds PETSc options (`solver.newton.petsc_options`) to the shipped
`linear_solver = "gmres-gamg"` (GMRES(100), GAMG with the rigid-body near-nullspace, Chebyshev +
SOR level smoothers, ksp_rtol 1e-3). Printed and merged into benchmarks/out/gamg_study.csv:
wall time, Newton and Krylov iterations, Krylov iterations per Newton iteration, peak memory and
the apex (every configuration must reach the same equilibrium).

    python benchmarks/gamg_study.py [--mesh 60 5] [--configs base rtol-1e-4 ...] [--ranks 2]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, merge_csv, run_cornea, warm_meshes  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
SCENE = ROOT / "demos" / "healthy-inflation.toml"
CONFIGS = {
    "base": {},  # the shipped defaults (ksp_rtol = solver.newton.linear_rtol, 1e-3)
    "rtol-1e-10": {"ksp_rtol": 1e-10},  # the default before this study
    "rtol-1e-6": {"ksp_rtol": 1e-6},
    "rtol-1e-4": {"ksp_rtol": 1e-4},
    "rtol-1e-3": {"ksp_rtol": 1e-3},
    "rtol-1e-2": {"ksp_rtol": 1e-2},
    "rtol-1e-1": {"ksp_rtol": 1e-1},
    "ew-1e-2": {"snes_ksp_ew": "true", "snes_ksp_ew_version": 1, "snes_ksp_ew_rtol0": 1e-2,
                "snes_ksp_ew_rtolmax": 1e-2},
    "reuse-interpolation": {"pc_gamg_reuse_interpolation": "true"},
    "restart-30": {"ksp_gmres_restart": 30},
    "threshold-0.01": {"pc_gamg_threshold": 0.01},
    "unsmoothed": {"pc_gamg_agg_nsmooths": 0},
    "no-aggressive": {"pc_gamg_aggressive_coarsening": 0},
    "aggressive-2": {"pc_gamg_aggressive_coarsening": 2},
    "smooth-1": {"mg_levels_ksp_max_it": 1},
    "smooth-3": {"mg_levels_ksp_max_it": 3},
    "lag-pc-2": {"snes_lag_preconditioner": 2, "snes_lag_preconditioner_persists": "false"},
    "rtol-1e-4+reuse": {"ksp_rtol": 1e-4, "pc_gamg_reuse_interpolation": "true"},
    "rtol-1e-2+reuse": {"ksp_rtol": 1e-2, "pc_gamg_reuse_interpolation": "true"},
    "rtol-1e-3+reuse": {"ksp_rtol": 1e-3, "pc_gamg_reuse_interpolation": "true"},
    "rtol-1e-4+restart-30": {"ksp_rtol": 1e-4, "ksp_gmres_restart": 30},
    "lu": None,  # the reference: Newton + MUMPS LU
}
FIELDS = ["config", "n_meridian", "n_layers", "ranks", "dofs", "status", "wall_s", "ramp_s",
          "newton_iterations", "krylov_iterations", "krylov_per_newton", "peak_rss_GiB_total", "apex_mm",
          "options"]


def run_config(name: str, n_m: int, n_l: int, ranks: int) -> dict:
    options = CONFIGS[name]
    overrides = [f"mesh.n_meridian={n_m}", f"mesh.n_layers={n_l}", 'mesh.symmetry="quarter"',
                 "loading.iop_mmHg=[15.0]"]
    if options is None:
        overrides.append('solver.newton.linear_solver="lu"')
    else:
        overrides.append('solver.newton.linear_solver="gmres-gamg"')
        overrides += [f"solver.newton.petsc_options.{k}={json.dumps(v)}" for k, v in options.items()]
    r = run_cornea(SCENE, overrides, OUT / f"gamg_study-{name}-{n_m}x{n_l}-n{ranks}", ranks=ranks,
                   timeout_s=3600)
    krylov = sum(e.get("linear_iterations", 0) for s in r["steps"] for e in s.get("solver", []))
    return {"config": name, "n_meridian": n_m, "n_layers": n_l, "ranks": ranks, "dofs": r["dofs"],
            "status": r["status"], "wall_s": round(r["wall_s"], 2), "ramp_s": round(r["ramp_s"], 2),
            "newton_iterations": r["iterations"], "krylov_iterations": krylov,
            "krylov_per_newton": round(krylov / max(r["iterations"], 1), 1),
            "peak_rss_GiB_total": round(r["peak_rss_mb"] / 1024, 3), "apex_mm": r["apex_mm"],
            "options": json.dumps(options)}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", nargs=2, type=int, default=[60, 5], metavar=("N_M", "N_L"))
    parser.add_argument("--configs", nargs="+", choices=sorted(CONFIGS), default=list(CONFIGS))
    parser.add_argument("--ranks", type=int, default=1)
    args = parser.parse_args(argv)
    n_m, n_l = args.mesh
    warm_meshes([(str(SCENE), n_m, n_l, "quarter")])
    rows = []
    for name in args.configs:
        row = run_config(name, n_m, n_l, args.ranks)
        print(json.dumps(row), flush=True)
        rows.append(row)
    merge_csv(OUT / "gamg_study.csv", rows, FIELDS,
              key=lambda r: (r["config"], str(r["n_meridian"]), str(r["n_layers"]), str(r["ranks"])))


if __name__ == "__main__":
    main()
