"""Scale: a GMRES + GAMG run of at least 1 million degrees of freedom within 24 GiB, and the
mpirun -n 2 speed-up at >= 200,000 degrees of freedom (issue 8).

Each case is one `cornea run` of the healthy scene at one IOP level (15 mmHg), run and timed by
benchmarks/_runner.py (wall time around the process, peak memory per rank). Prints one JSON
row per case and merges them into benchmarks/out/scale.csv (rows of cases not re-run are kept,
so `--only speedup` does not erase the 1M-dof row).

    python benchmarks/scale.py [--only big|speedup] [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, merge_csv, progress, run_cornea, warm_meshes  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
SCENE = ROOT / "demos" / "healthy-inflation.toml"
FIELDS = ["case", "n_meridian", "n_layers", "symmetry", "solver", "ranks", "dofs", "status", "wall_s",
          "solve_wall_s", "peak_rss_GiB_per_process", "newton_iterations", "apex_mm"]


def run_case(name, n_m, n_l, symmetry, solver, ranks, timeout_s):
    overrides = [f"mesh.n_meridian={n_m}", f"mesh.n_layers={n_l}", f'mesh.symmetry="{symmetry}"',
                 f'solver.newton.linear_solver="{solver}"', "loading.iop_mmHg=[15.0]"]
    r = run_cornea(SCENE, overrides, OUT / f"scale-{name}", ranks=ranks, timeout_s=timeout_s)
    return {"case": name, "n_meridian": n_m, "n_layers": n_l, "symmetry": symmetry, "solver": solver,
            "ranks": ranks, "dofs": r["dofs"], "status": r["status"], "wall_s": round(r["wall_s"], 2),
            "solve_wall_s": round(r["ramp_s"], 2), "peak_rss_GiB_per_process": round(r["peak_rss_max_rank_mb"] / 1024, 3),
            "newton_iterations": r["iterations"], "apex_mm": r["apex_mm"]}


def report_speedup(rows: list[dict]) -> None:
    by = {r["case"]: r for r in rows}
    for solver in ("lu", "gamg"):
        a, b = by.get(f"{solver}-1rank"), by.get(f"{solver}-2ranks")
        if a and b:
            print(f"{solver}: mpirun -n 2 speed-up {float(a['wall_s']) / float(b['wall_s']):.2f} (whole run), "
                  f"{float(a['solve_wall_s']) / max(float(b['solve_wall_s']), 1e-9):.2f} (solve only) "
                  f"at {a['dofs']} dofs")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", choices=["big", "speedup"], default=None)
    p.add_argument("--quick", action="store_true", help="smaller sizes (a smoke test of the script)")
    args = p.parse_args(argv)
    big = (120, 5) if args.quick else (472, 5)      # quarter: (N/2+1)^2 (N_L+1) nodes: 1.01 M dofs at 472
    mid = (60, 5) if args.quick else (236, 5)       # quarter: 255 k dofs
    cases = []
    if args.only in (None, "big"):
        cases.append(("gamg-1M", *big, "quarter", "gmres-gamg", 1))
    if args.only in (None, "speedup"):
        cases += [(f"{s}-{r}rank{'s' if r > 1 else ''}", *mid, "quarter", solver, r)
                  for s, solver in (("lu", "lu"), ("gamg", "gmres-gamg")) for r in (1, 2)]
    warm_meshes([(str(SCENE), n_m, n_l, sym) for _, n_m, n_l, sym, _, _ in cases])
    OUT.mkdir(parents=True, exist_ok=True)
    rows = []
    for case in cases:
        progress(f"scale: {case}")
        rows.append(run_case(*case, timeout_s=6 * 3600))
        print(json.dumps(rows[-1]), flush=True)
        merged = merge_csv(OUT / "scale.csv", rows, FIELDS, key=lambda r: r["case"])
    report_speedup(merged)


if __name__ == "__main__":
    main()
