"""Where the time of a `cornea run` goes, at N_M >= 52 (issue 8: Python overhead < 20 %).

Runs the healthy scene in this process under cProfile with PETSc's event log on, and splits
the wall time of the whole run (imports excluded: they happen before the clock starts) into

  petsc_linear_s     PCSetUp + KSPSolve events: MUMPS LU factorisation + triangular solves
                     (or GAMG set-up + GMRES); PETSc 3.25 logs PCSetUp outside KSPSolve
  petsc_snes_s       SNESSolve less its function/Jacobian evaluations (Python callbacks) and
                     the linear solves: line search, norms, vector updates
  dolfinx_s          the C++ assembly kernels, i.e. the own time of the dolfinx/fem frames
                     that call them (ECM residual, tangent, follower load)
  truss_s            the trusswork's vectorised forces/tangents and their insertion
                     (TrussAssembler.add_residual + add_tangent, cumulative)
  python_s           everything else: scene, mesh from the cache, model set-up and JIT load,
                     Python glue of the callbacks, load stepping, the outputs

and writes benchmarks/out/profile.csv, profile.png (stacked bars) and profile_<case>.txt (the
top of the cProfile, cumulative). Outputs (fields, plots, clinical) are on as in the scene
unless --no-output.

    .venv/bin/python benchmarks/overhead.py [--n-meridian 52 78] [--n-layers 3] [--no-output]

The split of a whole run as the shell sees it (start-up, model, solve, outputs, from outside
the process and summary.json "timings_s") is `benchmarks/startup.py`; `overhead.py --split
[startup.py's options]` runs it.
"""

from __future__ import annotations

import argparse
import cProfile
import csv
import io
import pstats
import sys
import time
from pathlib import Path

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py)
from petsc4py import PETSc

from cornea_fenicsx.cli import main as cornea_main

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"
SCENE = ROOT / "demos" / "healthy-inflation.toml"
CATEGORIES = ("petsc_linear_s", "petsc_snes_s", "dolfinx_s", "truss_s", "python_s")


def _event_time(name: str) -> float:
    return PETSc.Log.Event(name).getPerfInfo()["time"]


def _sum(stats, pick, column) -> float:
    """Sum of tottime (column 2) or cumtime (3) over the profile entries `pick` selects."""
    return sum(v[column] for (path, _, func), v in stats.stats.items() if pick(path, func))


def profile_run(n_m: int, n_l: int, outputs: bool) -> tuple[dict, str]:
    case = f"M{n_m}-L{n_l}"
    sets = [f"mesh.n_meridian={n_m}", f"mesh.n_layers={n_l}"]
    if not outputs:
        sets += ["output.fields=false", "output.plots=false", "output.clinical=false"]
    argv = ["run", str(SCENE), "-o", str(OUT / f"profile-{case}"), "--quiet"] + [a for s in sets for a in ("--set", s)]
    names = ("PCSetUp", "KSPSolve", "SNESSolve", "SNESFunctionEval", "SNESJacobianEval")
    before = {n: _event_time(n) for n in names}
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    rc = prof.runcall(cornea_main, argv)
    wall = time.perf_counter() - t0
    if rc != 0:
        raise SystemExit(f"cornea run failed with exit {rc}")
    stats = pstats.Stats(prof)
    ev = {n: _event_time(n) - before[n] for n in names}
    linear = ev["PCSetUp"] + ev["KSPSolve"]
    callbacks = ev["SNESFunctionEval"] + ev["SNESJacobianEval"]
    dolfinx_own = _sum(stats, lambda p, f: "/dolfinx/fem/" in p, 2)
    truss = _sum(stats, lambda p, f: p.endswith("truss_assembly.py") and f in ("add_residual", "add_tangent"), 3)
    row = {"case": case, "n_meridian": n_m, "n_layers": n_l, "outputs": outputs, "wall_s": wall,
           "petsc_linear_s": linear, "petsc_snes_s": max(ev["SNESSolve"] - linear - callbacks, 0.0),
           "dolfinx_s": dolfinx_own, "truss_s": truss}
    row["python_s"] = wall - sum(row[c] for c in CATEGORIES[:-1])
    row["python_fraction"] = row["python_s"] / wall
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("cumulative").print_stats(40)
    return row, text.getvalue()


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    left = [0.0] * len(rows)
    for cat in CATEGORIES:
        widths = [r[cat] for r in rows]
        ax.barh([r["case"] for r in rows], widths, left=left, label=cat[:-2])
        left = [a + b for a, b in zip(left, widths)]
    for k, r in enumerate(rows):
        ax.text(left[k], k, f"  Python {100 * r['python_fraction']:.0f} %", va="center", fontsize=8)
    ax.set_xlabel("wall time of the whole cornea run (s)")
    ax.legend(fontsize=7, ncol=3, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--split":
        sys.path.insert(0, str(Path(__file__).parent))
        import startup

        return startup.main(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-meridian", type=int, nargs="+", default=[52])
    ap.add_argument("--n-layers", type=int, default=3)
    ap.add_argument("--no-output", action="store_true", help="fields, plots and clinical off")
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    PETSc.Log.begin()
    # one untimed small run: the JIT cache and the first-import costs are not what we measure
    cornea_main(["run", str(SCENE), "-o", str(OUT / "profile-warm"), "--quiet", "--set", "mesh.n_meridian=8",
                 "--set", "loading.iop_mmHg=[1.0]"])
    rows = []
    for n_m in args.n_meridian:
        row, text = profile_run(n_m, args.n_layers, not args.no_output)
        rows.append(row)
        (OUT / f"profile_{row['case']}.txt").write_text(text)
        print(f"{row['case']}: wall {row['wall_s']:.2f} s = " + ", ".join(
            f"{c[:-2]} {row[c]:.2f}" for c in CATEGORIES) + f"; Python {100 * row['python_fraction']:.1f} %")
    with open(OUT / "profile.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, OUT / "profile.png")


if __name__ == "__main__":
    sys.exit(main())
