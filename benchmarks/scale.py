"""Scale: Newton's wall time and peak memory against the number of dofs, for each linear solver,
and the V-cycle dynamic relaxation's beside them, from 8k to 1M dofs, with the fitted power
laws and the mpirun -n 2 speed-up (issues 17 and 20).

Each case is one `cornea run` of the healthy scene, quarter model, N_L = 5, one IOP level
(15 mmHg), outputs off, run and timed by benchmarks/_runner.py (wall time around the process,
peak memory per rank). The linear solvers are the shipped "lu" (MUMPS) and "gmres-gamg"
(GMRES + GAMG, ksp_rtol = linear_rtol = 1e-3); LU stops at 255k dofs (its factor at 1M would
not fit). "dr-multigrid" is dynamic relaxation with the V-cycle mass and its defaults, to
‖R‖ ≤ 1e-10 ‖F‖, "dr-two-grid" the same with the two-grid mass, which holds no assembled fine
tangent (sizes whose N_M / 2 is even only) (Newton's last, quadratic step ends below that: equal tolerance). Rows are merged into benchmarks/out/scale.csv (cases not re-run are kept); the fits
are printed and drawn in docs/figures/scale.png:

    time ~ a N^p (solve: the level's own wall time), memory ~ c N^q, over N >= 10k dofs, 1 rank

and the crossover N* where the two solvers' time fits meet (workflows/memory.py's "auto" uses it).

    python benchmarks/scale.py [--only lu gmres-gamg dr-multigrid dr-two-grid speedup] [--sizes N_M ...] [--max-dofs N]
                               [--plot-only] [--quick]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, merge_csv, progress, run_cornea, warm_meshes  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
FIGURE = ROOT / "docs" / "figures" / "scale.png"
SCENE = ROOT / "demos" / "healthy-inflation.toml"
N_LAYERS = 5
SIZES = (40, 60, 84, 120, 170, 236, 472)  # N_M, quarter: (N_M/2 + 1)^2 (N_L + 1) nodes: 7.9k ... 1.01M dofs
LU_MAX_N_M = 236                           # 255k dofs; at 1M the factor would not fit in 24 GiB
SPEEDUP_N_M = (236, 472)                   # the mpirun -n 2 runs
FIT_MIN_DOFS = 10_000
FIELDS = ["case", "solver", "n_meridian", "n_layers", "ranks", "dofs", "status", "wall_s", "solve_s",
          "newton_iterations", "krylov_iterations", "krylov_per_newton", "peak_GiB_per_rank",
          "peak_GiB_total", "apex_mm", "dr_iterations"]
SOLVERS = ("lu", "gmres-gamg", "dr-multigrid", "dr-two-grid")
DR_MASS = {"dr-multigrid": "multigrid", "dr-two-grid": "two-grid"}


def dr_overrides(solver: str) -> list[str]:
    return ['solver.method="dynamic-relaxation"', f'solver.dynamic_relaxation.mass="{DR_MASS[solver]}"',
            "solver.dynamic_relaxation.rtol=1e-10"]


def dofs_of(n_meridian: int, n_layers: int = N_LAYERS) -> int:
    return 3 * (n_meridian // 2 + 1) ** 2 * (n_layers + 1)


def run_case(solver: str, n_m: int, ranks: int) -> dict:
    name = f"{solver}-{n_m}x{N_LAYERS}-n{ranks}"
    overrides = [f"mesh.n_meridian={n_m}", f"mesh.n_layers={N_LAYERS}", 'mesh.symmetry="quarter"',
                 "loading.iop_mmHg=[15.0]"]
    overrides += dr_overrides(solver) if solver in DR_MASS else [f'solver.newton.linear_solver="{solver}"']
    r = run_cornea(SCENE, overrides, OUT / f"scale-{name}", ranks=ranks, timeout_s=6 * 3600)
    krylov = sum(e.get("linear_iterations", 0) for s in r["steps"] for e in s.get("solver", []))
    newton = solver not in DR_MASS
    return {"case": name, "solver": solver, "n_meridian": n_m, "n_layers": N_LAYERS, "ranks": ranks,
            "dofs": r["dofs"], "status": r["status"], "wall_s": round(r["wall_s"], 2),
            "solve_s": round(r["ramp_s"], 2), "newton_iterations": r["iterations"] if newton else "",
            "krylov_iterations": krylov if newton else "",
            "krylov_per_newton": round(krylov / max(r["iterations"], 1), 1) if newton else "",
            "peak_GiB_per_rank": round(r["peak_rss_max_rank_mb"] / 1024, 3),
            "peak_GiB_total": round(r["peak_rss_mb"] / 1024, 3), "apex_mm": r["apex_mm"],
            "dr_iterations": "" if newton else r["iterations"]}


def cases(only: list[str], max_dofs: float) -> list[tuple[str, int, int]]:
    out = []
    if "lu" in only:
        out += [("lu", n, 1) for n in SIZES if n <= LU_MAX_N_M]
    if "gmres-gamg" in only:
        out += [("gmres-gamg", n, 1) for n in SIZES]
    if "dr-multigrid" in only:
        out += [("dr-multigrid", n, 1) for n in SIZES]
    if "dr-two-grid" in only:  # (its coarse grid N_M / 2 must be even for the quarter model)
        out += [("dr-two-grid", n, 1) for n in SIZES if n % 4 == 0]
    if "speedup" in only:
        out += [(s, n, 2) for n in SPEEDUP_N_M for s in ("lu", "gmres-gamg") if s != "lu" or n <= LU_MAX_N_M]
    return [c for c in out if dofs_of(c[1]) <= max_dofs]


def power_fit(points: list[tuple[float, float]]) -> tuple[float, float]:
    """(a, p) of y = a x^p, least squares in log-log."""
    xs, ys = [math.log(x) for x, _ in points], [math.log(y) for _, y in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    p = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    return math.exp(my - p * mx), p


def fits(rows: list[dict]) -> dict:
    """{solver: {"time": (a, p), "memory": (c, q), "points": n}} over the serial runs >= FIT_MIN_DOFS."""
    out = {}
    for solver in SOLVERS:
        ok = [r for r in rows if r["solver"] == solver and int(r["ranks"]) == 1 and r["status"] == "ok"
              and int(r["dofs"]) >= FIT_MIN_DOFS]
        if len(ok) >= 2:
            out[solver] = {"time": power_fit([(float(r["dofs"]), float(r["solve_s"])) for r in ok]),
                           "memory": power_fit([(float(r["dofs"]), float(r["peak_GiB_per_rank"])) for r in ok]),
                           "points": len(ok)}
    return out


def crossover(fit: dict, first: str = "lu", second: str = "gmres-gamg") -> float | None:
    """The dofs where two solvers' time fits meet (None: no fit or parallel lines)."""
    if first not in fit or second not in fit:
        return None
    (a1, p1), (a2, p2) = fit[first]["time"], fit[second]["time"]
    return math.exp(math.log(a2 / a1) / (p1 - p2)) if p1 != p2 else None


def report(rows: list[dict]) -> dict:
    fit = fits(rows)
    for solver, f in fit.items():
        (a, p), (c, q) = f["time"], f["memory"]
        print(f"{solver:11s} solve time ~ {a:.3g} N^{p:.2f} s, memory ~ {c:.3g} N^{q:.2f} GiB "
              f"(1 rank, {f['points']} sizes >= {FIT_MIN_DOFS} dofs)")
    n_star = crossover(fit)
    if n_star:
        print(f"the time fits cross at N* = {n_star:,.0f} dofs")
    for dr in DR_MASS:
        for other in ("lu", "gmres-gamg"):
            if dr in fit and other in fit:
                (a1, p1), (a2, p2) = fit[dr]["time"], fit[other]["time"]
                n_dr = crossover(fit, dr, other)
                where = f"at N = {n_dr:,.0f} dofs" if n_dr else "nowhere"
                print(f"{dr} against {other}: time ~ N^{p1:.2f} against N^{p2:.2f}; the fits meet {where}"
                      f"; at 1M dofs the fits give {a1 * 1e6 ** p1 / (a2 * 1e6 ** p2):.2f}x its time")
    by = {(r["solver"], int(r["n_meridian"]), int(r["ranks"])): r for r in rows if r["status"] == "ok"}
    for (solver, n_m, ranks), r in sorted(by.items()):
        one = by.get((solver, n_m, 1))
        if ranks == 2 and one:
            print(f"{solver}: mpirun -n 2 speed-up {float(one['wall_s']) / float(r['wall_s']):.2f} (whole run), "
                  f"{float(one['solve_s']) / float(r['solve_s']):.2f} (solve) at {r['dofs']} dofs")
    return {"fits": fit, "crossover_dofs": n_star}


def plot(rows: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure

    fit = fits(rows)
    fig = Figure(figsize=(10, 4.2))
    axes = [fig.add_axes((0.07, 0.13, 0.40, 0.78)), fig.add_axes((0.57, 0.13, 0.40, 0.78))]
    colours = {"lu": "tab:blue", "gmres-gamg": "tab:red", "dr-multigrid": "tab:green", "dr-two-grid": "tab:purple"}
    for ax, key, label in ((axes[0], "solve_s", "solve wall time (s)"), (axes[1], "peak_GiB_per_rank", "peak memory per rank (GiB)")):
        for solver, colour in colours.items():
            for ranks, marker in ((1, "o"), (2, "s")):
                pts = sorted((int(r["dofs"]), float(r[key])) for r in rows if r["solver"] == solver
                             and int(r["ranks"]) == ranks and r["status"] == "ok")
                if pts:
                    ax.plot(*zip(*pts), marker=marker, ls="-" if ranks == 1 else "none", color=colour,
                            mfc=colour if ranks == 1 else "none", label=f"{solver}, {ranks} rank{'s' * (ranks > 1)}")
            if solver in fit:
                a, p = fit[solver]["time" if key == "solve_s" else "memory"]
                xs = [FIT_MIN_DOFS, 1.1e6]
                ax.plot(xs, [a * x**p for x in xs], ":", color=colour, lw=1, label=f"fit: N^{p:.2f}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("dofs (quarter model, N_L = 5)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    n_star = crossover(fit)
    axes[0].set_title("one level to 15 mmHg" + (f"; fits cross at {n_star / 1e3:.0f}k dofs" if n_star else ""), fontsize=9)
    axes[1].set_title("peak resident memory", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", dpi=110)
    tmp.replace(path)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", nargs="+", choices=[*SOLVERS, "speedup"], default=[*SOLVERS, "speedup"])
    p.add_argument("--max-dofs", type=float, default=math.inf, help="skip the cases above this size")
    p.add_argument("--sizes", nargs="+", type=int, default=list(SIZES), help="N_M values to run (of SIZES)")
    p.add_argument("--plot-only", action="store_true", help="chart and fits of benchmarks/out/scale.csv")
    p.add_argument("--quick", action="store_true", help="up to 35k dofs (a smoke test of the script)")
    args = p.parse_args(argv)
    path = OUT / "scale.csv"
    rows = list(csv.DictReader(path.open())) if path.exists() else []
    if not args.plot_only:
        todo = [c for c in cases(args.only, 35_000 if args.quick else args.max_dofs) if c[1] in args.sizes]
        warm_meshes(sorted({(str(SCENE), n, N_LAYERS, "quarter") for _, n, _ in todo}))
        OUT.mkdir(parents=True, exist_ok=True)
        new = []
        for solver, n_m, ranks in todo:
            progress(f"scale: {solver} {n_m}x{N_LAYERS} on {ranks} rank(s)")
            new.append(run_case(solver, n_m, ranks))
            print(json.dumps(new[-1]), flush=True)
            rows = merge_csv(path, new, FIELDS, key=lambda r: r["case"])
    rows = [r for r in rows if "solver" in r and r.get("solver")]  # (rows of the older layout are dropped)
    report(rows)
    plot(rows, FIGURE)
    print(f"wrote {path} and {FIGURE}")


if __name__ == "__main__":
    main()
