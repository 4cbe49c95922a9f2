"""Issue 20's keratoconus criterion, measured against this machine's noise: DR's whole run over
Newton + LU's, in interleaved passes, with the outputs off and with the demo's own outputs.

One pass runs the keratoconus demo (half model, d_max = 1, 10 levels to 15 mmHg) four times:
Newton + LU and DR (the V-cycle mass, every default) with the outputs off, then both with the
scene's outputs (fields, figures, clinical maps: what a user's run writes). The order of the two
methods alternates from pass to pass, so a drift of the machine's speed during a pass favours
neither. Equal tolerance as in benchmarks/dr_scaling.py: DR stops at ||R|| <= 1e-10 ||F||,
Newton ends below it. Identical runs on this machine vary by up to ~30 % within minutes, so one
pair of runs cannot decide a 2x criterion; the median ratio of several passes can.

Each run is timed from outside (benchmarks/_runner.py: wall time around the process, its CPU
time, user + system, which this machine's stalls inflate less, and its solve from summary.json). Prints one line per pass and the medians; writes benchmarks/out/dr_ratio.csv
and docs/figures/dr_ratio.png (both atomically).

    python benchmarks/dr_ratio.py [--passes N] [--plot-only]
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _runner import ROOT, progress, run_cornea, warm_meshes, write_notes_csv  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
CSV = OUT / "dr_ratio.csv"
FIGURE = ROOT / "docs" / "figures" / "dr_ratio.png"
SCENE = ROOT / "demos" / "keratoconus.toml"
METHODS = {
    "newton-lu": ['solver.method="newton"', 'solver.newton.linear_solver="lu"'],
    "dr": ['solver.method="dynamic-relaxation"', "solver.dynamic_relaxation.rtol=1e-10",
           'solver.dynamic_relaxation.mass="multigrid"'],
}
# the scene's outputs back on (the runner turns them off first; a later --set wins)
OUTPUTS = {"off": [], "on": ["output.fields=true", "output.plots=true", "output.clinical=true"]}
FIELDS = ["pass", "outputs", "method", "status", "iterations", "wall_s", "cpu_s", "solve_s", "apex_mm"]


def run_pass(k: int) -> list[dict]:
    """The four runs of pass k (methods in alternating order)."""
    order = list(METHODS) if k % 2 == 0 else list(METHODS)[::-1]
    rows = []
    for outputs, extra in OUTPUTS.items():
        for method in order:
            r = run_cornea(SCENE, [*METHODS[method], *extra], OUT / f"dr_ratio-{method}-{outputs}",
                           timeout_s=600)
            rows.append({"pass": k, "outputs": outputs, "method": method, "status": r["status"],
                         "iterations": r["iterations"], "wall_s": round(r["wall_s"], 3),
                         "cpu_s": round(r["cpu_s"], 3),
                         "solve_s": round(r["ramp_s"], 3), "apex_mm": r["apex_mm"]})
    return rows


def ratios(rows: list[dict], outputs: str, column: str = "wall_s") -> list[float]:
    """DR's time over Newton + LU's, pass by pass (passes where both converged)."""
    by = {(int(r["pass"]), r["method"]): r for r in rows if r["outputs"] == outputs and r["status"] == "ok"}
    passes = sorted({p for p, _ in by})
    return [float(by[p, "dr"][column]) / float(by[p, "newton-lu"][column])
            for p in passes if (p, "dr") in by and (p, "newton-lu") in by]


def report(rows: list[dict]) -> None:
    for outputs in OUTPUTS:
        for column, what in (("wall_s", "wall time"), ("cpu_s", "CPU time"), ("solve_s", "solve alone")):
            values = ratios(rows, outputs, column)
            if values:
                print(f"outputs {outputs}, {what}: DR / Newton + LU = " + " ".join(f"{x:.2f}" for x in values)
                      + f"; median {statistics.median(values):.2f} (range {min(values):.2f}-{max(values):.2f})")
    apexes = [float(r["apex_mm"]) for r in rows if r["status"] == "ok"]
    if apexes:
        print(f"apex displacements agree to {max(apexes) - min(apexes):.1e} mm over {len(apexes)} runs")


def plot(rows: list[dict], path: Path) -> None:
    """The ratio of every pass, outputs off and on, wall and CPU time, against the 2x."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4.2), layout="constrained")
    ax = fig.subplots()
    for colour, outputs in enumerate(OUTPUTS):
        for column, style in (("wall_s", "o-"), ("cpu_s", "s:")):
            values = ratios(rows, outputs, column)
            if values:
                ax.plot(range(1, len(values) + 1), values, style, color=f"C{colour}",
                        label=f"outputs {outputs}, {column[:-2]}: median {statistics.median(values):.2f}")
    ax.axhline(2.0, color="k", ls="--", lw=1, label="issue 20: 2x")
    ax.set(xlabel="pass", ylabel="DR / Newton + LU",
           title="keratoconus demo, whole run, equal tolerance")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncols=2, loc="upper center", bbox_to_anchor=(0.5, -0.2))  # below: no point hidden
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--passes", type=int, default=5, help="interleaved passes (>= 1)")
    p.add_argument("--plot-only", action="store_true", help="redraw the figure from the CSV")
    args = p.parse_args(argv)
    if args.passes < 1:
        p.error("--passes must be >= 1")
    if args.plot_only:
        rows = list(csv.DictReader(CSV.open()))
        report(rows)
        plot(rows, FIGURE)
        return 0
    warm_meshes([(str(SCENE), 26, 3, "half")])
    OUT.mkdir(parents=True, exist_ok=True)
    rows = []
    for k in range(args.passes):
        progress(f"dr_ratio: pass {k + 1} of {args.passes}")
        rows += run_pass(k)
        print(" ".join(f"{r['method']}/{r['outputs']} {r['wall_s']:.2f} s" for r in rows[-4:]), flush=True)
    write_notes_csv(CSV, rows, FIELDS, notes=[])
    report(rows)
    plot(rows, FIGURE)
    print(f"wrote {CSV} and {FIGURE}")
    return 0 if all(r["status"] == "ok" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
