"""Benchmark: a stability map of the solvers (issue 8) over keratoconus severity and IOP.

For each severity d_max in {0, 0.5, 0.8, 0.9, 0.95, 0.99, 1} (demos/keratoconus.toml: the cone
1 mm inferior on the SI meridian, R_d = 2.5 mm; d_max = 0 is the healthy cornea) the half model
(N_M = 26, N_L = 3; N_M = 12 with --quick) is pressurised through IOP 5, 10, ..., 40 mmHg by
each solver:

  newton-lu         Newton + LU (MUMPS), backtracking line search (the default before "direct": LDLᵀ where the tangent is symmetric)
  newton-lu-every   the same with a Jacobian every iteration (jacobian_reuse = 0: Newton's method
                    proper; the default reuses it where an iteration contracted ||R|| tenfold)
  dr-rayleigh       dynamic relaxation, Gershgorin mass, Rayleigh damping (the DR default)
  dr-kinetic        dynamic relaxation, Gershgorin mass, kinetic damping
  dr-block-lanczos  dynamic relaxation, block mass scaled by Lanczos (not with --quick)

and in three material variants:

  standard          Table 2
  no-collagen       materials.collagen.k1_MPa = 0: the crosslinks carry the load alone and are
                    driven past their force peak (Lennard-Jones, peak at lambda ~ 1.109): a limit
                    load near 31 mmHg, beyond which no equilibrium exists under load control
  tension-only      materials.collagen.tension_only = true (no fibril compression stiffness)

(the variants at d_max in {0, 0.9, 1} only). Every run is a `cornea run` subprocess (_runner.py;
fields, plots and clinical output off) with a timeout; per run the CSV records the highest
IOP level converged, the last IOP actually converged (a cut-back sub-step may get beyond the
last level), the exit status, the failure reason from summary.json (solver reason: e.g.
DIVERGED_LINE_SEARCH, stagnated, more than N sub-steps, DR diverged / max_iterations), wall
time and iterations. "timeout" or "crash" (a traceback) is a bug: a run must end by itself
with exit status 0 or 3.

Output: benchmarks/out/stability.csv, benchmarks/out/stability.png (per variant: x = d_max,
y = IOP; filled = level converged, cross = the level that failed, per solver), a printed table.

    .venv/bin/python benchmarks/stability.py [--quick] [--timeout 600] [--solvers ...]
        [--variants ...] [--d-max 0,0.9,1] [--n-meridian 26] [--keep DIR] [--append] [--plot-only]

--methods-map: the map by load increment, scene, method and cut-backs off/on (issue 16), in
benchmarks/stability_methods.py; `stability.py --methods-map [options]` runs it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _runner as R  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"
SCENE = R.ROOT / "demos" / "keratoconus.toml"
D_MAX = [0.0, 0.5, 0.8, 0.9, 0.95, 0.99, 1.0]
VARIANT_D_MAX = [0.0, 0.9, 1.0]
LEVELS = [5.0 * k for k in range(1, 9)]
DR = "solver.method=dynamic-relaxation"
SOLVERS = {
    "newton-lu": ["solver.method=newton", "solver.newton.linear_solver=lu"],
    "newton-lu-every": ["solver.method=newton", "solver.newton.linear_solver=lu", "solver.newton.jacobian_reuse=0"],
    "dr-rayleigh": [DR, "solver.dynamic_relaxation.mass=gershgorin", "solver.dynamic_relaxation.damping=rayleigh"],
    "dr-kinetic": [DR, "solver.dynamic_relaxation.mass=gershgorin", "solver.dynamic_relaxation.damping=kinetic"],
    "dr-block-lanczos": [DR, "solver.dynamic_relaxation.mass=block", "solver.dynamic_relaxation.mass_scale=lanczos",
                         "solver.dynamic_relaxation.damping=rayleigh"],
}
VARIANTS = {
    "standard": [],
    "no-collagen": ["materials.collagen.k1_MPa=0.0"],
    "tension-only": ["materials.collagen.tension_only=true"],
}
COLUMNS = ["variant", "solver", "d_max", "n_m", "status", "exit", "highest_level_mmHg",
           "last_converged_mmHg", "levels_done", "reason", "wall_s", "cpu_s", "ramp_s", "iterations",
           "substeps", "cutbacks", "apex_mm", "peak_rss_mb", "failure", "command"]


def overrides(variant, solver, d_max, n_m) -> list[str]:
    return [f"mesh.n_meridian={n_m}", "mesh.n_layers=3", 'mesh.symmetry="half"', f"damage.d_max={d_max}",
            "loading.iop_mmHg=[" + ", ".join(f"{v:g}" for v in LEVELS) + "]",
            *VARIANTS[variant], *SOLVERS[solver]]


def run_name(r) -> str:
    return f"{r['variant']}-{r['solver']}-d{r['d_max']:g}-M{r['n_m']}"


def write_csv(rows, path: Path) -> None:
    notes = ["# benchmarks/stability.py: half model, keratoconus scene, IOP levels "
             + ", ".join(f"{v:g}" for v in LEVELS) + " mmHg; one `cornea run` per row.",
             "# highest_level_mmHg: last output level converged; last_converged_mmHg: last IOP "
             "converged (may be a cut-back sub-step past it); reason: the solver's, from summary.json."]
    R.write_notes_csv(path, rows, COLUMNS, notes)


def read_csv(path: Path) -> list[dict]:
    return R.read_notes_csv(path, ("n_m", "exit", "levels_done", "iterations", "substeps", "cutbacks"),
                            ("d_max", "highest_level_mmHg", "last_converged_mmHg", "wall_s", "cpu_s", "ramp_s",
                             "apex_mm", "peak_rss_mb"))


def print_table(rows) -> None:
    head = (f"{'variant':<12} {'solver':<16} {'d_max':>5} {'status':<8} {'exit':>4} {'reached':>7} "
            f"{'last_ok':>7} {'wall_s':>7} {'iters':>7} {'cutb':>4}  reason")
    print(head)
    print("-" * (len(head) + 30))
    for r in rows:
        print(f"{r['variant']:<12} {r['solver']:<16} {r['d_max']:>5g} {r['status']:<8} {r['exit']:>4} "
              f"{r['highest_level_mmHg']:>7g} {r['last_converged_mmHg']:>7.3g} {r['wall_s']:>7.1f} "
              f"{r['iterations']:>7} {r['cutbacks']:>4}  {r['reason']}")
    R.print_bugs(rows, run_name)


def plot(rows, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    variants = [v for v in VARIANTS if any(r["variant"] == v for r in rows)]
    solvers = [s for s in SOLVERS if any(r["solver"] == s for r in rows)]
    colours = dict(zip(SOLVERS, ["tab:blue", "tab:cyan", "tab:orange", "tab:green", "tab:purple"]))
    d_values = sorted({r["d_max"] for r in rows})
    xpos = {d: i for i, d in enumerate(d_values)}
    width = 0.8 / max(1, len(solvers))
    fig, axes = plt.subplots(1, len(variants), figsize=(4.8 * len(variants) + 1, 5.2), squeeze=False)
    for ax, variant in zip(axes[0], variants):
        for k, solver in enumerate(solvers):
            off = (k - (len(solvers) - 1) / 2) * width
            for r in (q for q in rows if q["variant"] == variant and q["solver"] == solver):
                x = xpos[r["d_max"]] + off
                ok = [v for v in LEVELS if v <= r["highest_level_mmHg"] + 1e-9]
                ax.scatter([x] * len(ok), ok, marker="o", s=30, color=colours[solver], zorder=3)
                if r["status"] != "ok":
                    nxt = LEVELS[len(ok)] if len(ok) < len(LEVELS) else None
                    if nxt is not None:
                        mark = {"failed": "x", "timeout": "s", "crash": "*"}.get(r["status"], "^")
                        ax.scatter([x], [nxt], marker=mark, s=60, color=colours[solver] if mark == "x" else "red",
                                   zorder=4)
                    if r["last_converged_mmHg"] > r["highest_level_mmHg"] + 1e-9:
                        ax.plot([x - width / 2.5, x + width / 2.5], [r["last_converged_mmHg"]] * 2,
                                color=colours[solver], lw=1.5)
        ax.set_xticks(range(len(d_values)), [f"{d:g}" for d in d_values])
        ax.set_xlim(-0.6, len(d_values) - 0.4)
        ax.set_ylim(0, LEVELS[-1] + 3)
        ax.set_yticks([0] + LEVELS)
        ax.set_xlabel("keratoconus severity d_max")
        ax.set_ylabel("IOP, mmHg")
        n_m = rows[0]["n_m"]
        ax.set_title(f"{variant} (half model, N_M={n_m})", fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
    handles = [Line2D([], [], marker="o", ls="", color=colours[s], label=s) for s in solvers]
    handles += [Line2D([], [], marker="x", ls="", color="k", label="level failed (exit 3)"),
                Line2D([], [], color="k", lw=1.5, label="last sub-step converged"),
                Line2D([], [], marker="s", ls="", color="red", label="timeout (bug)"),
                Line2D([], [], marker="*", ls="", color="red", label="crash (bug)")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# --methods-map (issue 16, part 5): load increment x scene x method, cut-backs off and on
# ---------------------------------------------------------------------------------------------

def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--methods-map" in argv:
        import stability_methods

        return stability_methods.main([a for a in argv if a != "--methods-map"])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods-map", action="store_true",
                    help="the map by load increment, scene, method and cut-backs off/on (issue 16; "
                         "`--methods-map --help` for its options)")
    ap.add_argument("--quick", action="store_true", help="N_M = 12, Newton and DR-Rayleigh only")
    ap.add_argument("--n-meridian", type=int, default=None)
    ap.add_argument("--solvers", default=None, help="comma-separated, of " + ", ".join(SOLVERS))
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--d-max", default=None, help="comma-separated severities (default all 7)")
    ap.add_argument("--timeout", type=float, default=600.0, help="per run, s")
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--plot-only", action="store_true")
    ap.add_argument("--append", action="store_true",
                    help="add to the rows already in the CSV (a row of the same variant, solver, d_max, N_M is replaced)")
    ap.add_argument("--csv", type=Path, default=OUT / "stability.csv")
    ap.add_argument("--png", type=Path, default=OUT / "stability.png")
    args = ap.parse_args(argv)
    if args.plot_only:
        rows = read_csv(args.csv)
        print_table(rows)
        plot(rows, args.png)
        return 0
    n_m = args.n_meridian or (12 if args.quick else 26)
    default_solvers = "newton-lu,dr-rayleigh" if args.quick else "newton-lu,dr-rayleigh,dr-kinetic,dr-block-lanczos"
    solvers = [s.strip() for s in (args.solvers or default_solvers).split(",") if s.strip()]
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    d_all = [float(d) for d in args.d_max.split(",")] if args.d_max else D_MAX
    for name, table in (("solver", SOLVERS), ("variant", VARIANTS)):
        for x in (solvers if name == "solver" else variants):
            if x not in table:
                ap.error(f"unknown {name} {x!r}; allowed: {', '.join(table)}")
    specs = [dict(variant=v, solver=s, d_max=d, n_m=n_m) for v in variants for s in solvers
             for d in (d_all if v == "standard" else [d for d in d_all if d in VARIANT_D_MAX] or d_all)]
    work = args.keep or Path(tempfile.mkdtemp(prefix="cornea-stability-"))
    R.progress(f"stability: {len(specs)} runs (timeout {args.timeout:g} s each), output dirs under {work}")
    R.warm_meshes([(str(SCENE), n_m, 3, "half")])
    R.warm_jit(sorted({(SCENE, ('mesh.symmetry="half"', *VARIANTS[s["variant"]], *SOLVERS[s["solver"]]))
                       for s in specs}), work)
    rows = []
    for k, spec in enumerate(specs):
        res = R.run_cornea(SCENE, overrides(spec["variant"], spec["solver"], spec["d_max"], n_m),
                           work / run_name(spec), 1, args.timeout)
        row = dict(spec, **res)
        row["highest_level_mmHg"] = max([s["iop_mmHg"] for s in res["steps"]], default=0.0)
        rows.append(row)
        R.progress(f"[{k + 1}/{len(specs)}] {run_name(spec)}: {res['status']} to {row['highest_level_mmHg']:g} "
                   f"mmHg (last {res['last_converged_mmHg']:.4g}), {res['wall_s']:.1f} s"
                   + (f" -- {res['reason'] or res['stderr_tail']}" if res["status"] != "ok" else ""))
    if args.append and args.csv.exists():
        key = lambda r: (r["variant"], r["solver"], float(r["d_max"]), int(r["n_m"]))  # noqa: E731
        new = {key(r) for r in rows}
        rows = [r for r in read_csv(args.csv) if key(r) not in new] + rows
        order = {v: i for i, v in enumerate(VARIANTS)}, {s: i for i, s in enumerate(SOLVERS)}
        rows.sort(key=lambda r: (order[0].get(r["variant"], 9), order[1].get(r["solver"], 9), r["d_max"]))
    return R.finish(rows, args.csv, args.png, write_csv, print_table, plot)


if __name__ == "__main__":
    sys.exit(main())
