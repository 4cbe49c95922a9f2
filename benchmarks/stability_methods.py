"""Benchmark: a stability map that separates the methods (issue 16, part 5), with and without
cut-backs. The old map (benchmarks/stability.py) cannot: cut-back stepping hides each method's
own robustness. Axes:

  increment  40 mmHg in N = 1, 2, 4, 8, 16 equal load steps (loading.iop_max_mmHg = 40,
             loading.steps = N); for arc-length initial_arc_length = max_arc_length = 1/N
             (one arc step is about one load increment), the target 40 mmHg
  scene      standard, tension-only, no-collagen (all d_max = 0), and the keratoconus demo's
             damage with standard collagen at d_max = 0.5 (kc-0.5), 0.9 (kc-0.9), 1 (kc-1)
  method     newton          Newton + LU (MUMPS), backtracking line search, predictor (defaults but LU)
             newton-basic    the same without line search (solver.newton.line_search = "basic": the full step)
             newton-nopred   the same without predictor (solver.predictor = false)
             dr-rayleigh     DR, Gershgorin mass, Rayleigh damping
             dr-block-lanczos  DR, block mass scaled by Lanczos, Rayleigh damping
             arc-length      Crisfield arc length (LDLᵀ), target 40 mmHg
  cut-backs  off: solver.max_cutbacks = 0 (arc-length: min_arc_length = initial_arc_length, the
             arc length fixed at 1/N) | on: the defaults (8 halvings, 64 sub-steps per level;
             arc-length: min_arc_length 1e-6, adapted up to 1/N)

Half model, N_M = 12, N_L = 3 (--n-meridian), runs two at a time (--jobs). A cell is
"converged" when the run exits 0 with status completed (arc-length: completed or limit-load,
the path followed to a limit load short of the target, which is the right answer where there
is one). Per cell: the reason of a failure (the solver's, from summary.json; arc-length:
path.end), iterations (summed over the converged levels / path points: the failing level's are
not in summary.json), wall time, the last IOP converged (a cut-back sub-step may lie past the
last level), the highest IOP converged (arc-length: the path's maximum) and the limit load
(arc-length's path.limit_load). Output: benchmarks/out/stability_methods.csv,
docs/figures/stability_methods.png, a printed table; docs/stability-map.md discusses it.

    .venv/bin/python benchmarks/stability_methods.py [--steps 1,2,4,8,16] [--scenes ...]
        [--methods ...] [--cutbacks off,on] [--jobs 2] [--timeout 300] [--n-meridian 12]
        [--keep DIR] [--append] [--plot-only]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _runner as R  # noqa: E402

from stability import OUT, SCENE, SOLVERS  # noqa: E402  (the old map's folder, scene, solvers)

MM_OUT_CSV = OUT / "stability_methods.csv"
MM_OUT_PNG = R.ROOT / "docs" / "figures" / "stability_methods.png"
MM_TARGET = 40.0
MM_STEPS = [1, 2, 4, 8, 16]
MM_SCENES = {  # name: (d_max, overrides)
    "standard": (0.0, []),
    "tension-only": (0.0, ["materials.collagen.tension_only=true"]),
    "no-collagen": (0.0, ["materials.collagen.k1_MPa=0.0"]),
    "kc-0.5": (0.5, []),
    "kc-0.9": (0.9, []),
    "kc-1": (1.0, []),
}
NEWTON_LU = ["solver.method=newton", "solver.newton.linear_solver=lu"]
MM_METHODS = {
    "newton": NEWTON_LU,
    "newton-basic": NEWTON_LU + ['solver.newton.line_search="basic"'],
    "newton-nopred": NEWTON_LU + ["solver.predictor=false"],
    "dr-rayleigh": SOLVERS["dr-rayleigh"],
    "dr-block-lanczos": SOLVERS["dr-block-lanczos"],
    "arc-length": ['solver.method="arc-length"'],
}
MM_CUTBACKS = ("off", "on")
MM_COLUMNS = ["scene", "d_max", "method", "load_steps", "cutback_mode", "n_m", "converged", "status", "summary_status",
              "exit", "reason", "iterations", "substeps", "cutbacks", "arc_points", "wall_s", "ramp_s",
              "last_converged_mmHg", "highest_converged_mmHg", "limit_load_mmHg", "limit_apex_mm", "path_end",
              "failure", "command"]


def mm_overrides(scene: str, method: str, steps: int, cutbacks: str, n_m: int) -> list[str]:
    d_max, extra = MM_SCENES[scene]
    o = [f"mesh.n_meridian={n_m}", "mesh.n_layers=3", 'mesh.symmetry="half"', f"damage.d_max={d_max}",
         "loading.iop_mmHg=[]", f"loading.iop_max_mmHg={MM_TARGET:g}", f"loading.steps={steps}",
         *extra, *MM_METHODS[method]]
    if cutbacks == "off":
        o.append("solver.max_cutbacks=0")
    if method == "arc-length":
        ds = repr(1.0 / steps)
        o += [f"solver.arc_length.initial_arc_length={ds}", f"solver.arc_length.max_arc_length={ds}"]
        if cutbacks == "off":
            o.append(f"solver.arc_length.min_arc_length={ds}")
    return o


def mm_name(spec) -> str:
    return f"{spec['scene']}-{spec['method']}-N{spec['load_steps']}-cb{spec['cutback_mode']}-M{spec['n_m']}"


def mm_row(spec, res, outdir: Path) -> dict:
    import json

    row = dict(spec, **res)
    path = {}
    try:
        path = json.loads((outdir / "summary.json").read_text()).get("path") or {}
    except (OSError, ValueError):
        pass
    steps = row.pop("steps")  # the levels, summarised here
    row["highest_converged_mmHg"] = max([s["iop_mmHg"] for s in steps], default=0.0)
    row["arc_points"] = len(steps) if spec["method"] == "arc-length" else 0
    limit = path.get("limit_load") or {}
    row["limit_load_mmHg"] = limit.get("iop_mmHg", math.nan)
    row["limit_apex_mm"] = limit.get("apex_displacement_mm", math.nan)
    row["path_end"] = path.get("end", "")
    ok = {"completed", "limit-load"} if spec["method"] == "arc-length" else {"completed"}
    row["converged"] = res["exit"] == 0 and res["summary_status"] in ok
    if not row["reason"]:
        row["reason"] = row["path_end"] if (row["path_end"] and not row["path_end"].startswith("target_load")) \
            else ("" if row["converged"] else (res["failure"] or res["stderr_tail"])[:200])
    if res["status"] == "timeout":
        row["reason"] = "timeout"
    return row


MM_SOURCE = "the working tree's src/"


def _git_head() -> str:
    import subprocess
    try:
        return subprocess.run(["git", "-C", str(R.ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, env=dict(os.environ, GIT_OPTIONAL_LOCKS="0")).stdout.strip()
    except OSError:
        return "?"


def mm_write_csv(rows, path: Path) -> None:
    notes = [f"# cornea_fenicsx from {MM_SOURCE}; repository HEAD {_git_head()}; {time.strftime('%Y-%m-%d %H:%M')}.",
             f"# benchmarks/stability.py --methods-map: half model, N_L=3, keratoconus demo scene; 0 -> "
             f"{MM_TARGET:g} mmHg in `load_steps` equal increments (arc-length: arc length 1/load_steps); "
             "one `cornea run` per row.",
             "# cutback_mode off: solver.max_cutbacks=0 (arc-length: min_arc_length = initial); on: defaults. "
             "converged: exit 0 and status completed (arc-length: or limit-load).",
             "# iterations: summed over converged levels/points (not the failing one); last_converged_mmHg: the last "
             "IOP converged (cut-back sub-step or path point); limit_load_mmHg: arc-length's path.limit_load."]
    R.write_notes_csv(path, rows, MM_COLUMNS, notes)


def mm_read_csv(path: Path) -> list[dict]:
    rows = R.read_notes_csv(path, ("load_steps", "n_m", "exit", "iterations", "substeps", "cutbacks", "arc_points"),
                            ("d_max", "wall_s", "ramp_s", "last_converged_mmHg", "highest_converged_mmHg",
                             "limit_load_mmHg", "limit_apex_mm"))
    for r in rows:
        r["converged"] = r["converged"] == "True"
    return rows


def _mm_cell(r) -> str:
    """A cell of the compact table: 'ok' (converged to the target), 'LL29.9' (arc-length at a
    limit load), '!25.0' (failed, last IOP converged), 'T' timeout, 'C' crash."""
    if r["status"] == "timeout":
        return "T" + (f"{r['last_converged_mmHg']:.3g}" if r["last_converged_mmHg"] > 0 else "")
    if r["status"] == "crash":
        return "CRASH"
    if r["converged"]:
        if r["summary_status"] == "limit-load":
            return f"LL{r['limit_load_mmHg']:.4g}"
        return "ok"
    return f"x{r['last_converged_mmHg']:.3g}"


def mm_print_table(rows) -> None:
    scenes = [s for s in MM_SCENES if any(r["scene"] == s for r in rows)]
    methods = [m for m in MM_METHODS if any(r["method"] == m for r in rows)]
    steps = sorted({r["load_steps"] for r in rows})
    by = {(r["scene"], r["method"], r["load_steps"], r["cutback_mode"]): r for r in rows}
    print("cells: off/on cut-backs; ok = converged to 40 mmHg, LLp = arc-length stopped at the limit load p mmHg, "
          "xp = failed, last IOP converged p mmHg, T = timeout")
    for scene in scenes:
        print(f"\n{scene}" + "".join(f"{'N=' + str(n):>19}" for n in steps))
        for m in methods:
            cells = []
            for n in steps:
                a, b = by.get((scene, m, n, "off")), by.get((scene, m, n, "on"))
                cells.append(f"{(_mm_cell(a) if a else '-') + '/' + (_mm_cell(b) if b else '-'):>19}")
            print(f"  {m:<17}" + "".join(cells))
    head = (f"{'scene':<12} {'method':<16} {'N':>2} {'cb':<3} {'conv':<4} {'status':<7} {'exit':>4} {'last':>7} "
            f"{'limit':>7} {'wall_s':>6} {'iters':>6} {'cutb':>4}  reason")
    print("\n" + head)
    print("-" * (len(head) + 30))
    for r in rows:
        print(f"{r['scene']:<12} {r['method']:<16} {r['load_steps']:>2} {r['cutback_mode']:<3} "
              f"{'yes' if r['converged'] else 'no':<4} {r['status']:<7} {r['exit']:>4} "
              f"{r['last_converged_mmHg']:>7.4g} "
              f"{r['limit_load_mmHg']:>7.4g} {r['wall_s']:>6.1f} {r['iterations']:>6} {r['cutbacks']:>4}  "
              f"{r['reason'][:90]}")
    R.print_bugs(rows, mm_name)


def mm_plot(rows, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    scenes = [s for s in MM_SCENES if any(r["scene"] == s for r in rows)]
    methods = [m for m in MM_METHODS if any(r["method"] == m for r in rows)]
    steps = sorted({r["load_steps"] for r in rows})
    ypos = {m: len(methods) - 1 - i for i, m in enumerate(methods)}
    xpos = {n: math.log2(n) for n in steps}
    cmap = plt.get_cmap("viridis")
    norm = matplotlib.colors.Normalize(0, MM_TARGET)
    ncol = 3
    nrow = math.ceil(len(scenes) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.6 * ncol, 3.9 * nrow + 1.3), squeeze=False)
    for ax in axes.flat[len(scenes):]:
        ax.set_visible(False)
    n_m = rows[0]["n_m"]
    for ax, scene in zip(axes.flat, scenes):
        limits = []
        for r in (q for q in rows if q["scene"] == scene):
            x = xpos[r["load_steps"]] + (-0.2 if r["cutback_mode"] == "off" else 0.2)
            y = ypos[r["method"]]
            reached = r["last_converged_mmHg"] if not r["converged"] else (
                r["limit_load_mmHg"] if r["summary_status"] == "limit-load" else MM_TARGET)
            face = cmap(norm(reached))
            if r["status"] == "timeout":
                ax.scatter([x], [y], marker="s", s=90, facecolor="none", edgecolor="red", lw=1.6, zorder=4)
            elif r["status"] == "crash":
                ax.scatter([x], [y], marker="*", s=140, color="red", zorder=4)
            elif r["converged"] and r["summary_status"] == "limit-load":
                ax.scatter([x], [y], marker="D", s=70, color=face, edgecolor="k", lw=0.6, zorder=3)
                limits.append(r["limit_load_mmHg"])
            elif r["converged"]:
                ax.scatter([x], [y], marker="o", s=80, color=face, edgecolor="k", lw=0.6, zorder=3)
            else:
                ax.scatter([x], [y], marker="X", s=80, color=face, edgecolor="k", lw=0.4, zorder=3)
            if not r["converged"] or r["status"] == "timeout":
                ax.annotate(f"{r['last_converged_mmHg']:.3g}", (x, y), xytext=(0, -11), textcoords="offset points",
                            ha="center", va="top", fontsize=6)
        ax.set_yticks(range(len(methods)), list(reversed(methods)), fontsize=8)
        ax.set_xticks([xpos[n] for n in steps], [str(n) for n in steps])
        ax.set_xlim(-0.6, math.log2(steps[-1]) + 0.6)
        ax.set_ylim(-0.7, len(methods) - 0.4)
        ax.set_xlabel(f"load steps to {MM_TARGET:g} mmHg (left: cut-backs off, right: on)", fontsize=8)
        d_max = MM_SCENES[scene][0]
        title = f"{scene} (d_max = {d_max:g}, half, N_M = {n_m})"
        arc_on_target = [q for q in rows if q["scene"] == scene and q["method"] == "arc-length" and q["converged"]
                         and q["summary_status"] == "completed"]
        if limits:
            lo, hi = min(limits), max(limits)
            title += f"\narc-length: limit load {lo:.6g}" + (f"–{hi:.6g}" if hi - lo > 5e-3 else "") + " mmHg"
        elif arc_on_target:
            title += f"\narc-length: no limit load up to {MM_TARGET:g} mmHg"
        ax.set_title(title, fontsize=9)
        for k in range(len(steps) - 1):
            ax.axvline((xpos[steps[k]] + xpos[steps[k + 1]]) / 2, color="0.85", lw=0.8, zorder=0)
        for k in range(len(methods) - 1):
            ax.axhline(k + 0.5, color="0.9", lw=0.6, zorder=0)
    fig.subplots_adjust(left=0.07, right=0.9, bottom=0.09 + 0.06 / nrow, top=1 - 0.12 / nrow, wspace=0.45,
                        hspace=0.5)
    sm = matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap)
    cbar = fig.colorbar(sm, cax=fig.add_axes((0.925, 0.25, 0.012, 0.5)))
    cbar.set_label("IOP reached (failed: last converged; ◆: limit load), mmHg", fontsize=8)
    handles = [Line2D([], [], marker="o", ls="", mfc="0.6", mec="k", ms=8, label=f"converged to {MM_TARGET:g} mmHg"),
               Line2D([], [], marker="D", ls="", mfc="0.6", mec="k", ms=7,
                      label="arc-length: stopped at a limit load (exit 0)"),
               Line2D([], [], marker="X", ls="", mfc="0.6", mec="k", ms=8,
                      label="failed, exit 3 (label: last IOP converged)"),
               Line2D([], [], marker="s", ls="", mfc="none", mec="red", ms=8, label="timeout (bug?)"),
               Line2D([], [], marker="*", ls="", color="red", ms=10, label="crash (bug)")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _mm_cost(spec) -> float:
    """A rough run time, to start the longest runs first (two at a time)."""
    c = 1.0 + 0.1 * spec["load_steps"]
    if spec["method"].startswith("dr"):
        c *= 20.0
        if spec["scene"] == "no-collagen" and spec["cutback_mode"] == "on":
            c *= 10.0
    elif spec["scene"] == "no-collagen" and spec["cutback_mode"] == "on":
        c *= 3.0
    return c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="stability.py --methods-map", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", default=",".join(map(str, MM_STEPS)), help="comma-separated numbers of load steps")
    ap.add_argument("--scenes", default=",".join(MM_SCENES), help="comma-separated, of " + ", ".join(MM_SCENES))
    ap.add_argument("--methods", default=",".join(MM_METHODS), help="comma-separated, of " + ", ".join(MM_METHODS))
    ap.add_argument("--cutbacks", default="off,on")
    ap.add_argument("--skip", default="", help="comma-separated METHOD:N pairs not run (e.g. dr-rayleigh:1)")
    ap.add_argument("--n-meridian", type=int, default=12)
    ap.add_argument("--src", type=Path, default=None,
                    help="run the cornea_fenicsx package under DIR/src (PYTHONPATH) instead of the working "
                         "tree's: a snapshot while the tree is being edited, e.g. "
                         "`mkdir DIR && git archive HEAD src | tar -x -C DIR`")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (each one serial)")
    ap.add_argument("--timeout", type=float, default=300.0, help="per run, s")
    ap.add_argument("--keep", type=Path, default=None)
    ap.add_argument("--plot-only", action="store_true")
    ap.add_argument("--append", action="store_true",
                    help="add to the rows already in the CSV (a row of the same cell is replaced)")
    ap.add_argument("--csv", type=Path, default=MM_OUT_CSV)
    ap.add_argument("--png", type=Path, default=MM_OUT_PNG)
    args = ap.parse_args(argv)
    if args.plot_only:
        rows = mm_read_csv(args.csv)
        mm_print_table(rows)
        mm_plot(rows, args.png)
        return 0
    split = lambda text: [x.strip() for x in text.split(",") if x.strip()]  # noqa: E731
    scenes, methods, modes = split(args.scenes), split(args.methods), split(args.cutbacks)
    steps = [int(n) for n in split(args.steps)]
    skip = {(m, int(n)) for m, n in (p.split(":") for p in split(args.skip))}
    for name, chosen, table in (("scene", scenes, MM_SCENES), ("method", methods, MM_METHODS),
                                ("cut-back mode", modes, MM_CUTBACKS)):
        for x in chosen:
            if x not in table:
                ap.error(f"unknown {name} {x!r}; allowed: {', '.join(table)}")
    n_m = args.n_meridian
    global MM_SOURCE
    if args.src is not None:
        src = (args.src / "src").resolve()
        if not (src / "cornea_fenicsx" / "__init__.py").exists():
            ap.error(f"--src: no cornea_fenicsx package under {src}")
        os.environ["PYTHONPATH"] = str(src) + (os.pathsep + os.environ["PYTHONPATH"]
                                               if os.environ.get("PYTHONPATH") else "")
        MM_SOURCE = f"{src} (--src)"
    specs = [dict(scene=sc, d_max=MM_SCENES[sc][0], method=m, load_steps=n, cutback_mode=cb, n_m=n_m)
             for sc in scenes for m in methods for n in steps for cb in modes if (m, n) not in skip]
    work = args.keep or Path(tempfile.mkdtemp(prefix="cornea-stability-methods-"))
    R.progress(f"stability --methods-map: {len(specs)} runs, {args.jobs} at a time (timeout {args.timeout:g} s "
               f"each), N_M = {n_m}, output dirs under {work}")
    t0 = time.perf_counter()
    R.warm_meshes([(str(SCENE), n_m, 3, "half")])
    R.warm_jit(sorted({(SCENE, ('mesh.symmetry="half"', "loading.iop_mmHg=[]", *MM_SCENES[s["scene"]][1],
                                *MM_METHODS[s["method"]], f"damage.d_max={s['d_max']}")) for s in specs}), work)
    R.progress(f"warm-up {time.perf_counter() - t0:.0f} s")
    done = []

    def one(spec):
        outdir = work / mm_name(spec)
        res = R.run_cornea(SCENE, mm_overrides(spec["scene"], spec["method"], spec["load_steps"], spec["cutback_mode"],
                                               n_m), outdir, 1, args.timeout)
        row = mm_row(spec, res, outdir)
        done.append(row)
        R.progress(f"[{len(done)}/{len(specs)}] {mm_name(spec)}: {'converged' if row['converged'] else res['status']}"
                   f" (last {row['last_converged_mmHg']:.4g} mmHg"
                   + (f", limit load {row['limit_load_mmHg']:.4g}" if row["limit_load_mmHg"] == row["limit_load_mmHg"]
                      else "") + f"), {res['wall_s']:.1f} s" + (f" -- {row['reason']}" if row["reason"] else ""))
        return row

    t1 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        list(pool.map(one, sorted(specs, key=_mm_cost, reverse=True)))
    R.progress(f"map: {time.perf_counter() - t1:.0f} s for {len(specs)} runs (+ {t1 - t0:.0f} s warm-up)")
    order = ({s: i for i, s in enumerate(MM_SCENES)}, {m: i for i, m in enumerate(MM_METHODS)})
    key = lambda r: (r["scene"], r["method"], int(r["load_steps"]), r["cutback_mode"], int(r["n_m"]))  # noqa: E731
    rows = done
    if args.append and args.csv.exists():
        new = {key(r) for r in rows}
        rows = [r for r in mm_read_csv(args.csv) if key(r) not in new] + rows
    rows.sort(key=lambda r: (order[0].get(r["scene"], 99), order[1].get(r["method"], 99), r["load_steps"],
                             MM_CUTBACKS.index(r["cutback_mode"])))
    return R.finish(rows, args.csv, args.png, mm_write_csv, mm_print_table, mm_plot)


if __name__ == "__main__":
    sys.exit(main())
