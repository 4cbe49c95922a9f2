"""Benchmark: cost against accuracy over discretisation, element, solver, symmetry and ranks
(issue 8), on the healthy scene (demos/healthy-inflation.toml: IOP 0 -> 30 mmHg in the shipped
10 levels) and the keratoconus scene (demos/keratoconus.toml: d_max = 1, its shipped 10 levels to
15 mmHg; symmetry full or half only, the cone breaks y = 0).

Every run is a subprocess `cornea run SCENE -o DIR --quiet --set ...` with `output.fields`,
`output.plots` and `output.clinical` off (the solve is timed, not the output), see _runner.py:
wall time around the subprocess, the ramp's own time (sum of the levels' wall_s), peak memory
(/usr/bin/time -f %M per process, summed over MPI ranks), total iterations (Newton or DR,
summary steps), the apex displacement at the last level, and two comparisons:

  solver_rel_err_same_mesh   |apex - apex_LU| / |apex_LU| against Newton + LU (MUMPS) on the
      same (scene, N_M, N_L, element), rank 1, symmetry full when the matrix has it: the error
      of the method (and of the symmetry reduction, which is exact for these scenes).
  mesh_dependence_rel        (apex - apex_finest) / apex_finest against the finest N_M of the
      matrix (N_L = 3, q1, Newton + LU). NOT a discretisation error: the coupled model is
      mesh-dependent by design (the crosslink shape factor f̄ and the trusswork follow the mesh,
      paper §3.2), so this is a model difference; it is reported to show how much the answer
      moves with the user's choice of mesh (and of element: q1-sri changes the volumetric term).

Output: benchmarks/out/pareto.csv (notes as leading '#' lines), benchmarks/out/pareto.png
(log-log: solver error against wall time, and mesh dependence against wall time; one marker per
method, one colour per symmetry), a printed table.

    .venv/bin/python benchmarks/pareto.py [--quick | --matrix quick|default|scaling]
        [--scenes healthy,keratoconus] [--timeout 900] [--keep DIR] [--plot-only] [--dry-run]

--quick: a small matrix (< 5 min on 2 cores); default: a moderate one (< 30 min on 2 cores,
71 runs, 17 min when the machine was quiet); --matrix scaling: the full healthy model at
N_M = 26, 40, 52 on 1 and 2 ranks (to pareto_scaling.csv / .png).
Runs are sequential; on a shared machine the timings are noisy (compare ratios within a run).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _runner as R  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"
SCENES = {"healthy": R.ROOT / "demos" / "healthy-inflation.toml",
          "keratoconus": R.ROOT / "demos" / "keratoconus.toml"}
DR = "solver.method=dynamic-relaxation"
SOLVERS = {
    "newton-lu": ["solver.method=newton", "solver.newton.linear_solver=lu"],
    "newton-lu-lag2": ["solver.method=newton", "solver.newton.linear_solver=lu", "solver.newton.jacobian_lag=2"],
    "newton-gamg": ["solver.method=newton", "solver.newton.linear_solver=gmres-gamg"],
    "dr-rayleigh": [DR, "solver.dynamic_relaxation.mass=gershgorin",
                    "solver.dynamic_relaxation.damping=rayleigh"],
    "dr-kinetic": [DR, "solver.dynamic_relaxation.mass=gershgorin",
                   "solver.dynamic_relaxation.damping=kinetic"],
    "dr-block-lanczos": [DR, "solver.dynamic_relaxation.mass=block",
                         "solver.dynamic_relaxation.mass_scale=lanczos",
                         "solver.dynamic_relaxation.damping=rayleigh"],
}
EXACT_SYMMETRY = {"healthy": "quarter", "keratoconus": "half"}
ALL4 = ["newton-lu", "newton-gamg", "dr-rayleigh", "dr-kinetic"]


def block(scene, n_m, sym, solvers, element=("q1",), ranks=(1,), n_l=(3,)):
    return dict(scene=[scene], n_m=list(n_m), n_l=list(n_l), element=list(element),
                solver=list(solvers), symmetry=list(sym), ranks=list(ranks))


QUICK = [
    block("healthy", [8, 12], ["quarter"], ALL4),
    block("healthy", [8, 12, 16], ["quarter"], ["newton-lu"], element=["q1", "q1-sri"]),
    block("healthy", [12], ["full", "half"], ["newton-lu", "dr-rayleigh"]),
    block("healthy", [12], ["full"], ["newton-lu"], ranks=[2]),
    block("keratoconus", [8, 12], ["half"], ["newton-lu", "dr-rayleigh"]),
    block("keratoconus", [12], ["full"], ["newton-lu"]),
]

DEFAULT = [
    # healthy: mesh dependence (quarter is exact), both elements, and N_L at the paper's N_M
    block("healthy", [8, 12, 16, 20, 26, 34], ["quarter"], ["newton-lu"], element=["q1", "q1-sri"]),
    block("healthy", [26], ["quarter"], ["newton-lu"], n_l=[1, 5]),
    # healthy: every method on every symmetry at two sizes, and at the paper's mesh
    block("healthy", [12, 20], ["full", "half", "quarter"], ALL4),
    block("healthy", [26], ["quarter"], ALL4 + ["dr-block-lanczos", "newton-lu-lag2"]),
    block("healthy", [26], ["full"], ["newton-lu", "newton-lu-lag2", "newton-gamg"]),
    block("healthy", [20], ["full", "quarter"], ["newton-lu", "dr-rayleigh"], element=["q1-sri"]),
    # healthy: two ranks
    block("healthy", [20], ["full"], ["newton-lu", "newton-gamg", "dr-rayleigh"], ranks=[2]),
    block("healthy", [26], ["full"], ["newton-lu"], ranks=[2]),
    # keratoconus (d_max = 1, to 15 mmHg): half is exact for a cone on the SI meridian
    block("keratoconus", [8, 12, 16, 20, 26], ["half"], ["newton-lu"]),
    block("keratoconus", [12, 20], ["full", "half"], ALL4),
    block("keratoconus", [20], ["half"], ["newton-lu"], element=["q1-sri"]),
    block("keratoconus", [20], ["full"], ["newton-lu", "dr-rayleigh"], ranks=[2]),
]

# larger meshes than the paper's, for the size at which the solvers' ranking could change, on 1 and
# 2 ranks (healthy, full model: the worst case of symmetry). Written to pareto_scaling.csv/png.
SCALING = [
    block("healthy", [26, 40, 52], ["full"], ["newton-lu", "dr-block-lanczos"], ranks=[1, 2]),
    block("healthy", [40], ["full"], ["newton-gamg"]),
]
MATRICES = {"quick": QUICK, "default": DEFAULT, "scaling": SCALING}

KEYS = ("scene", "n_m", "n_l", "symmetry", "element", "solver", "ranks")


def expand(blocks, scenes) -> list[dict]:
    runs, seen = [], set()
    for b in blocks:
        for values in itertools.product(*(b[k] for k in ("scene", "n_m", "n_l", "symmetry", "element",
                                                          "solver", "ranks"))):
            spec = dict(zip(KEYS, values))
            key = tuple(values)
            if spec["scene"] in scenes and key not in seen:
                seen.add(key)
                runs.append(spec)
    # every (scene, mesh, element) needs its Newton-LU reference, and the finest q1 mesh too
    for spec in list(runs):
        if not any(_is_reference(r, spec) for r in runs):
            ref = dict(spec, solver="newton-lu", ranks=1, symmetry=EXACT_SYMMETRY[spec["scene"]])
            if tuple(ref[k] for k in KEYS) not in seen:
                seen.add(tuple(ref[k] for k in KEYS))
                runs.append(ref)
    return runs


def _is_reference(r, spec) -> bool:
    return (r["solver"] == "newton-lu" and r["ranks"] == 1 and r["element"] == spec["element"]
            and all(r[k] == spec[k] for k in ("scene", "n_m", "n_l")))


def overrides(spec) -> list[str]:
    return [f"mesh.n_meridian={spec['n_m']}", f"mesh.n_layers={spec['n_l']}",
            f'mesh.symmetry="{spec["symmetry"]}"', f'model.element="{spec["element"]}"',
            *SOLVERS[spec["solver"]]]


def run_name(spec) -> str:
    return "{scene}-M{n_m}-L{n_l}-{symmetry}-{element}-{solver}-np{ranks}".format(**spec)


def method_label(row) -> str:
    label = row["solver"] + ("+sri" if row["element"] == "q1-sri" else "")
    return label + (f" np{row['ranks']}" if int(row["ranks"]) > 1 else "")


def compare(rows: list[dict]) -> None:
    """Fill solver_rel_err_same_mesh and mesh_dependence_rel (see the module docstring)."""
    sym_order = {"full": 0, "half": 1, "quarter": 2}
    ok = [r for r in rows if r["status"] == "ok"]
    for r in rows:
        refs = sorted((q for q in ok if _is_reference(q, r)), key=lambda q: sym_order[q["symmetry"]])
        ref = refs[0] if refs else None
        finest = [q for q in ok if q["scene"] == r["scene"] and q["solver"] == "newton-lu"
                  and q["element"] == "q1" and q["n_l"] == 3 and q["ranks"] == 1]
        finest = max(finest, key=lambda q: (q["n_m"], -sym_order[q["symmetry"]]), default=None)
        r["ref_apex_mm"] = ref["apex_mm"] if ref else math.nan
        r["ref_run"] = run_name(ref) if ref else ""
        r["finest_apex_mm"] = finest["apex_mm"] if finest else math.nan
        r["finest_run"] = run_name(finest) if finest else ""
        good = r["status"] == "ok"
        r["solver_rel_err_same_mesh"] = (abs(r["apex_mm"] - r["ref_apex_mm"]) / abs(r["ref_apex_mm"])
                                         if good and ref else math.nan)
        r["mesh_dependence_rel"] = ((r["apex_mm"] - r["finest_apex_mm"]) / r["finest_apex_mm"]
                                    if good and finest else math.nan)


COLUMNS = ["scene", "n_m", "n_l", "symmetry", "element", "solver", "ranks", "status", "exit",
           "dofs", "wall_s", "cpu_s", "ramp_s", "peak_rss_mb", "peak_rss_max_rank_mb", "iterations",
           "substeps", "cutbacks", "levels_done", "iop_reached", "apex_mm", "ref_apex_mm",
           "solver_rel_err_same_mesh", "finest_apex_mm", "mesh_dependence_rel", "ref_run",
           "finest_run", "failure", "command"]
NOTES = [
    "# benchmarks/pareto.py: one `cornea run` per row, output.fields/plots/clinical off (solve timed, not output).",
    "# wall_s: around the subprocess (start-up included); cpu_s: user+system summed over ranks; ramp_s: sum of "
    "the levels' wall_s; peak_rss_mb: /usr/bin/time %M per process summed over ranks.",
    "# solver_rel_err_same_mesh: |apex - apex(Newton LU, same scene/N_M/N_L/element, rank 1)| / |apex_ref| "
    "(method + symmetry error).",
    "# mesh_dependence_rel: (apex - apex(finest N_M, q1, Newton LU)) / apex_finest: a MODEL difference, not "
    "a discretisation error (the coupled model's crosslink shape factor follows the mesh, paper 3.2).",
    "# Shared machine: timings are noisy; compare ratios within one run of this script.",
]


INT_COLUMNS = ("n_m", "n_l", "ranks", "exit", "dofs", "iterations", "substeps", "cutbacks", "levels_done")
FLOAT_COLUMNS = ("wall_s", "cpu_s", "ramp_s", "peak_rss_mb", "peak_rss_max_rank_mb", "iop_reached", "apex_mm",
                 "ref_apex_mm", "solver_rel_err_same_mesh", "finest_apex_mm", "mesh_dependence_rel")


def write_csv(rows, path: Path) -> None:
    R.write_notes_csv(path, rows, COLUMNS, NOTES)


def read_csv(path: Path) -> list[dict]:
    return R.read_notes_csv(path, INT_COLUMNS, FLOAT_COLUMNS)


def _fmt(v, spec):
    if isinstance(v, float) and math.isnan(v):
        return "-"
    return format(v, spec)


def print_table(rows) -> None:
    head = (f"{'scene':<11} {'N_M':>3} {'N_L':>3} {'sym':<7} {'elem':<6} {'solver':<16} {'np':>2} "
            f"{'status':<7} {'dofs':>6} {'wall_s':>7} {'cpu_s':>7} {'ramp_s':>7} {'RSS_MB':>7} {'iters':>6} "
            f"{'apex_mm':>10} {'solver_err':>10} {'mesh_dep':>9}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['scene']:<11} {r['n_m']:>3} {r['n_l']:>3} {r['symmetry']:<7} {r['element']:<6} "
              f"{r['solver']:<16} {r['ranks']:>2} {r['status']:<7} {r['dofs']:>6} "
              f"{_fmt(r['wall_s'], '7.1f')} {_fmt(r['cpu_s'], '7.1f')} {_fmt(r['ramp_s'], '7.1f')} {_fmt(r['peak_rss_mb'], '7.0f')} "
              f"{r['iterations']:>6} {_fmt(r['apex_mm'], '10.6f')} "
              f"{_fmt(r['solver_rel_err_same_mesh'], '10.1e')} {_fmt(r['mesh_dependence_rel'], '+9.2e')}")
    for r in rows:
        if r["status"] != "ok":
            print(f"\n{run_name(r)}: {r['status']} (exit {r['exit']}): {r['failure'] or r.get('stderr_tail', '')}"
                  f"\n  reproduce: {r['command']}")


FLOOR = 1e-16


def pareto_front(points):
    """Indices of the non-dominated (time, error) points, by increasing time."""
    front, best = [], math.inf
    for i in sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1])):
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


SOLVER_MARKERS = {"newton-lu": "o", "newton-lu-lag2": "p", "newton-gamg": "s", "dr-rayleigh": "D", "dr-kinetic": "^",
                  "dr-block-lanczos": "v"}
SYMMETRY_COLOURS = {"full": "tab:blue", "half": "tab:orange", "quarter": "tab:green"}


def _marker(ax, r, x, y):
    """One run: marker = solver, colour = symmetry, hollow = 2 ranks, centre dot = q1-sri."""
    colour = SYMMETRY_COLOURS[r["symmetry"]]
    hollow = int(r["ranks"]) > 1
    ax.scatter(x, y, marker=SOLVER_MARKERS.get(r["solver"], "P"), s=52 if hollow else 46,
               facecolor="none" if hollow else colour, edgecolor=colour if hollow else "k",
               linewidth=1.4 if hollow else 0.4, zorder=3)
    if r["element"] == "q1-sri":
        ax.scatter(x, y, marker=".", s=14, color="k", zorder=4)


def plot(rows, path: Path) -> None:
    """Per scene: (left) the method error at equal mesh against wall time, log-log, with the
    Pareto front; (right) the signed mesh dependence (model difference, %) against wall time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    scenes = [s for s in SCENES if any(r["scene"] == s for r in rows)]
    fig, axes = plt.subplots(len(scenes), 2, figsize=(13, 5.0 * len(scenes)), squeeze=False)
    for i, scene in enumerate(scenes):
        sub = [r for r in rows if r["scene"] == scene and r["status"] == "ok"]
        ax = axes[i][0]
        pts = []
        for r in sub:
            if math.isnan(r["solver_rel_err_same_mesh"]):
                continue
            err = max(r["solver_rel_err_same_mesh"], FLOOR)
            pts.append((r["wall_s"], err))
            _marker(ax, r, r["wall_s"], err)
        if pts:
            front = [pts[k] for k in pareto_front(pts)]
            ax.step([p[0] for p in front], [p[1] for p in front], where="post", color="0.5",
                    lw=0.8, ls="--", zorder=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.axhline(FLOOR, color="0.7", lw=0.6, ls=":")
        ax.set_ylabel("|apex - apex(Newton-LU)| / apex(Newton-LU)\n(1e-16 = identical)")
        ax.set_title(f"{scene}: method error at equal mesh (vs Newton-LU, same N_M, N_L, element)",
                     fontsize=9)
        ax = axes[i][1]
        for r in sub:
            if math.isnan(r["mesh_dependence_rel"]):
                continue
            y = 100 * r["mesh_dependence_rel"]
            _marker(ax, r, r["wall_s"], y)
            if r["solver"] == "newton-lu" and int(r["ranks"]) == 1:
                ax.annotate(f"{r['n_m']}" + (f"/L{r['n_l']}" if r["n_l"] != 3 else ""), (r["wall_s"], y),
                            fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.set_xscale("log")
        ax.axhline(0, color="0.7", lw=0.6)
        finest = next((r for r in sub if r["solver"] == "newton-lu" and r.get("finest_run") == run_name(r)), None)
        label = f"N_M={finest['n_m']} {finest['symmetry']}, q1, LU" if finest else "finest"
        ax.set_ylabel("(apex - apex_finest) / apex_finest, %")
        ax.set_title(f"{scene}: mesh dependence vs the finest mesh ({label})\n(a model difference, "
                     "not a discretisation error; labels: N_M[/N_L])", fontsize=9)
        for ax in axes[i]:
            ax.set_xlabel("wall time of the run, s (subprocess, start-up included)")
            ax.grid(True, which="both", alpha=0.25)
    solvers = [s for s in SOLVER_MARKERS if any(r["solver"] == s for r in rows)]
    handles = [Line2D([], [], marker=SOLVER_MARKERS[s], ls="", color="0.6", markeredgecolor="k", label=s)
               for s in solvers]
    handles += [Line2D([], [], marker="s", ls="", color=c, label=s) for s, c in SYMMETRY_COLOURS.items()]
    handles += [Line2D([], [], marker="o", ls="", markerfacecolor="none", markeredgecolor="0.3", label="2 ranks"),
                Line2D([], [], marker=".", ls="", color="k", label="q1-sri"),
                Line2D([], [], color="0.5", ls="--", label="Pareto front")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.tight_layout(rect=(0, 0.05 if len(scenes) > 1 else 0.1, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small matrix (< 5 min); = --matrix quick")
    ap.add_argument("--matrix", choices=list(MATRICES), default=None,
                    help="quick | default (< 30 min) | scaling (full model N_M 26/40/52, 1 and 2 ranks; "
                    "writes pareto_scaling.csv/png)")
    ap.add_argument("--scenes", default="healthy,keratoconus")
    ap.add_argument("--timeout", type=float, default=900.0, help="per run, s")
    ap.add_argument("--keep", type=Path, default=None, help="keep every run's output directory under DIR")
    ap.add_argument("--plot-only", action="store_true", help="redraw pareto.png and the table from pareto.csv")
    ap.add_argument("--csv", type=Path, default=None, help="default benchmarks/out/pareto[_scaling].csv")
    ap.add_argument("--png", type=Path, default=None, help="default benchmarks/out/pareto[_scaling].png")
    ap.add_argument("--dry-run", action="store_true", help="list the runs and exit")
    args = ap.parse_args(argv)
    matrix = args.matrix or ("quick" if args.quick else "default")
    suffix = "_scaling" if matrix == "scaling" else ""
    args.csv = args.csv or OUT / f"pareto{suffix}.csv"
    args.png = args.png or OUT / f"pareto{suffix}.png"

    if args.plot_only:
        rows = read_csv(args.csv)
        print_table(rows)
        plot(rows, args.png)
        return 0
    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    specs = expand(MATRICES[matrix], scenes)
    if args.dry_run:
        for s in specs:
            print(run_name(s))
        print(f"{len(specs)} runs")
        return 0
    work = args.keep or Path(tempfile.mkdtemp(prefix="cornea-pareto-"))
    R.progress(f"pareto: {len(specs)} runs, memory by {R.memory_probe()}, output dirs under {work}")
    R.warm_meshes([(str(SCENES[s["scene"]]), s["n_m"], s["n_l"], s["symmetry"]) for s in specs])
    R.warm_jit(sorted({(SCENES[s["scene"]], tuple([f'mesh.symmetry="{EXACT_SYMMETRY[s["scene"]]}"',
                                                   f'model.element="{s["element"]}"', *SOLVERS[s["solver"]]]))
                       for s in specs}), work)
    rows = []
    for k, spec in enumerate(specs):
        name = run_name(spec)
        res = R.run_cornea(SCENES[spec["scene"]], overrides(spec), work / name, spec["ranks"], args.timeout)
        row = dict(spec, **res)
        rows.append(row)
        R.progress(f"[{k + 1}/{len(specs)}] {name}: {res['status']} {res['wall_s']:.1f} s, "
                   f"{res['iterations']} it., apex {res['apex_mm']:.6f} mm"
                   + (f" -- {res['failure'] or res['stderr_tail']}" if res["status"] != "ok" else ""))
    compare(rows)
    return R.finish(rows, args.csv, args.png, write_csv, print_table, plot)


if __name__ == "__main__":
    sys.exit(main())
