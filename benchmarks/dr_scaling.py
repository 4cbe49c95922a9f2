"""Dynamic relaxation against Newton as the mesh grows, at equal tolerance (issue 20).

Each case is one `cornea run` (outputs off) timed by benchmarks/_runner.py: wall time around
the process, peak memory per rank, DR iterations. Three scenes:

* `healthy-1level`: the healthy quarter cornea, one level 0 -> 15 mmHg, on (N_M, N_L) =
  (26, 3), (60, 5), (120, 5) (2.4k, 17k, 67k dofs): iterations per level and their growth;
* `healthy-ramp`: the healthy demo's 10 levels to 30 mmHg on (26, 3);
* `keratoconus`: the keratoconus demo (half model, d_max = 1, 10 levels to 15 mmHg).

Methods: Newton + LU (MUMPS; `newton-lu-every` with a Jacobian every iteration, the default
reuses it where an iteration cut ||R|| tenfold), Newton + GMRES/GAMG, DR with the column-block
mass (Lanczos scale) and DR with the V-cycle mass (`mass = "multigrid"`): Lanczos scale with
spectral or Rayleigh damping, the defaults (the V-cycle's bound λ_max ≤ 1, Rayleigh damping, the
automatic stiffness damping), and the defaults with β = 0 (safety 1.1: the V-cycle DR before
the stiffness damping) or β = 0.25 (safety 1.3) from the start.
Equal tolerance: DR stops at ||R|| <= 1e-10 ||F||; Newton ends below that (||R|| <= atol =
1e-12 N, ~1e-11 ||F||, whether its last step is a Newton or a chord step). Prints one JSON row
per case, writes benchmarks/out/dr_scaling.csv and docs/figures/dr_scaling.png (both
atomically).

    python benchmarks/dr_scaling.py [--quick] [--only healthy-1level|healthy-ramp|keratoconus]
                                    [--methods NAME ...] [--large] [--plot-only]
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, merge_csv, progress, run_cornea, warm_meshes  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
FIGURE = ROOT / "docs" / "figures" / "dr_scaling.png"
HEALTHY = ROOT / "demos" / "healthy-inflation.toml"
KERATOCONUS = ROOT / "demos" / "keratoconus.toml"
DR = ["solver.method=\"dynamic-relaxation\"", "solver.dynamic_relaxation.rtol=1e-10"]
METHODS = {
    "newton-lu": ['solver.method="newton"', 'solver.newton.linear_solver="lu"'],
    "newton-gamg": ['solver.method="newton"', 'solver.newton.linear_solver="gmres-gamg"'],
    # Newton's method proper: a Jacobian every iteration (the default reuses it, jacobian_reuse)
    "newton-lu-every": ['solver.method="newton"', 'solver.newton.linear_solver="lu"',
                        "solver.newton.jacobian_reuse=0"],
    "dr-block": DR + ['solver.dynamic_relaxation.mass="block"',
                      'solver.dynamic_relaxation.mass_scale="lanczos"'],
    "dr-multigrid": DR + ['solver.dynamic_relaxation.mass="multigrid"',
                          'solver.dynamic_relaxation.mass_scale="lanczos"',
                          'solver.dynamic_relaxation.damping="spectral"'],
    "dr-multigrid-rayleigh": DR + ['solver.dynamic_relaxation.mass="multigrid"',
                                   'solver.dynamic_relaxation.mass_scale="lanczos"'],
    "dr-multigrid-bound": DR + ['solver.dynamic_relaxation.mass="multigrid"'],
    # the V-cycle mass as it was before the stiffness damping (β = 0, safety 1.1), and with
    # β = 0.25 (safety 1.3) from the start instead of the automatic switch
    "dr-multigrid-no-stiffness": DR + ['solver.dynamic_relaxation.mass="multigrid"',
                                       "solver.dynamic_relaxation.stiffness_damping=0"],
    "dr-multigrid-stiffness": DR + ['solver.dynamic_relaxation.mass="multigrid"',
                                    "solver.dynamic_relaxation.stiffness_damping=0.25"],
    # the V-cycle without the strain limit (step_length.py; the take-backs the only guard)
    "dr-multigrid-no-limit": DR + ['solver.dynamic_relaxation.mass="multigrid"',
                                   "solver.dynamic_relaxation.strain_limit=0"],
    # the V-cycle without the exact solve of the damaged region (as before it, on keratoconus)
    "dr-multigrid-no-region": DR + ['solver.dynamic_relaxation.mass="multigrid"',
                                    "solver.dynamic_relaxation.damaged_region_solve=false"],
}
MESHES = [(26, 3), (60, 5), (120, 5)]
LARGE = (236, 5)  # 254,898 dofs (quarter): --large
FIELDS = ["scene", "method", "n_meridian", "n_layers", "dofs", "status", "levels", "substeps",
          "iterations", "iterations_per_substep", "wall_s", "solve_s", "peak_rss_GiB", "apex_mm"]


def cases(quick: bool, only: str | None, methods: list[str], large: bool = False):
    meshes = MESHES[:2] if quick else MESHES + ([LARGE] if large else [])
    out = []
    if only in (None, "healthy-1level"):
        out += [("healthy-1level", HEALTHY, m, n_m, n_l, ["loading.iop_mmHg=[15.0]",
                                                          'mesh.symmetry="quarter"'])
                for n_m, n_l in meshes for m in methods
                if not (m == "dr-block" and n_m > 60 and quick)]
    if only in (None, "healthy-ramp"):
        out += [("healthy-ramp", HEALTHY, m, 26, 3, ['mesh.symmetry="quarter"']) for m in methods]
    if only in (None, "keratoconus"):
        out += [("keratoconus", KERATOCONUS, m, 26, 3, []) for m in methods]
    return out


def run_case(scene_name, scene, method, n_m, n_l, extra):
    overrides = [f"mesh.n_meridian={n_m}", f"mesh.n_layers={n_l}", *extra, *METHODS[method]]
    r = run_cornea(scene, overrides, OUT / f"dr_scaling-{scene_name}-{method}-{n_m}x{n_l}",
                   timeout_s=1800)
    return {"scene": scene_name, "method": method, "n_meridian": n_m, "n_layers": n_l,
            "dofs": r["dofs"], "status": r["status"], "levels": r["levels_done"],
            "substeps": r["substeps"], "iterations": r["iterations"],
            "iterations_per_substep": round(r["iterations"] / max(r["substeps"], 1), 1),
            "wall_s": round(r["wall_s"], 2), "solve_s": round(r["ramp_s"], 2),
            "peak_rss_GiB": round(r["peak_rss_max_rank_mb"] / 1024, 3), "apex_mm": r["apex_mm"]}


def plot(path: Path, rows: list[dict]) -> None:
    """Wall time and iterations per sub-step against dofs, one level to 15 mmHg; the figure is
    left as it is when the CSV holds no such row (e.g. after `--only keratoconus`)."""
    from matplotlib.figure import Figure

    if not any(r["scene"] == "healthy-1level" and r["status"] == "ok" for r in rows):
        print(f"no one-level rows in the CSV: {path} left as it is")
        return

    fig = Figure(figsize=(10, 4), layout="constrained")
    ax_t, ax_i = fig.subplots(1, 2)
    for colour, method in enumerate(METHODS):
        pts = sorted((int(r["dofs"]), float(r["wall_s"]), float(r["iterations_per_substep"]))
                     for r in rows if r["scene"] == "healthy-1level" and r["method"] == method
                     and r["status"] == "ok")
        if not pts:
            continue
        dofs, wall, its = zip(*pts)
        ax_t.loglog(dofs, wall, "o-", color=f"C{colour}", label=method)
        if method.startswith("dr"):  # one colour per method on both panels
            ax_i.loglog(dofs, its, "o-", color=f"C{colour}", label=method)
    ax_t.set(xlabel="dofs (quarter model)", ylabel="wall s, one level to 15 mmHg",
             title="time (outputs off)")
    ax_i.set(xlabel="dofs (quarter model)", ylabel="DR iterations per sub-step",
             title="iterations at ||R|| <= 1e-10 ||F||")
    from matplotlib.ticker import NullFormatter

    for ax in (ax_t, ax_i):
        ax.xaxis.set_minor_formatter(NullFormatter())  # the minor labels overlap
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="the two smaller meshes only")
    p.add_argument("--only", choices=["healthy-1level", "healthy-ramp", "keratoconus"])
    p.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS))
    p.add_argument("--large", action="store_true", help="also the 255k-dof mesh (236 x 5)")
    p.add_argument("--plot-only", action="store_true", help="redraw the figure from the CSV")
    args = p.parse_args(argv)
    path = OUT / "dr_scaling.csv"
    if args.plot_only:
        plot(FIGURE, list(csv.DictReader(path.open())))
        return
    todo = cases(args.quick, args.only, args.methods, args.large)
    warm_meshes(sorted({(str(scene), n_m, n_l, "quarter" if scene == HEALTHY else "half")
                        for _, scene, _, n_m, n_l, _ in todo}))
    OUT.mkdir(parents=True, exist_ok=True)
    rows = []
    for case in todo:
        progress(f"dr_scaling: {case[0]} {case[2]} {case[3]}x{case[4]}")
        rows.append(run_case(*case))
        print(json.dumps(rows[-1]), flush=True)
    merged = merge_csv(path, rows, FIELDS, key=lambda r: (r["scene"], r["method"], str(r["n_meridian"]),
                                                          str(r["n_layers"])))
    plot(FIGURE, merged)
    print(f"wrote {path} and {FIGURE}")


if __name__ == "__main__":
    main()
