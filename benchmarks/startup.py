"""Where a whole `cornea run` goes, from the shell's point of view: start-up, model, solve,
outputs (issue 15: `make demo` <= 2 s, outputs <= 15 % of the wall time).

For each case it runs `cornea run SCENE -o DIR --quiet` as a subprocess, `--repeats` times
each with outputs on (as shipped) and off (`output.fields/plots/clinical = false`),
interleaved, and takes the median of each:

  wall_s       wall time around the subprocess, as `make demo` sees it
  start_up_s   wall_s minus the run's own total (summary.json "timings_s"): the interpreter,
               the imports (MPI, PETSc, dolfinx) and the scene, before the job starts
  model_s      mesh from the cache, forms (JIT cache look-up), trusswork, boundary conditions
  solve_s      the IOP ramp less the per-level outputs
  outputs_s    in the run: per-level files and fields, the clinical report, the last
               figures waited for (the plot workers draw the rest beside the solve)
  outputs_share  (wall_on - wall_off) / wall_on: what the outputs cost the user, contention
               of the plot workers with the solve included; the issue's measure. The median
               over the repeats of each pair's share (the two runs back to back, so that a
               slow spell of the machine, which changes a run's wall time by more than the
               outputs cost, hits both alike), with its quartiles (outputs_share_q1, _q3)

plus `cornea check SCENE` (imports and validation only). Writes benchmarks/out/startup.csv
and docs/figures/startup.png (stacked bars).

--compare REV also times the same cases at git revision REV (a worktree under benchmarks/out,
run with this venv and PYTHONPATH=its src; its own demos), interleaved with the current tree:
wall time only (older runs write no "timings_s"). Writes benchmarks/out/startup_compare.csv.

    .venv/bin/python benchmarks/startup.py [--repeats 5] [--cases healthy keratoconus full]
                                           [--compare REV]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORNEA = ROOT / ".venv" / "bin" / "cornea"
OUT = ROOT / "benchmarks" / "out"
FIGURE = ROOT / "docs" / "figures" / "startup.png"
OFF = ["--set", "output.fields=false", "--set", "output.plots=false", "--set", "output.clinical=false"]
CASES = {
    "healthy": (ROOT / "demos" / "healthy-inflation.toml", []),
    "keratoconus": (ROOT / "demos" / "keratoconus.toml", []),
    "full": (ROOT / "demos" / "healthy-inflation.toml", ["--set", 'mesh.symmetry="full"']),
}
PARTS = ("start_up_s", "model_s", "solve_s", "outputs_s")


def timed_run(scene: Path, extra: list[str], outdir: Path, tree: Path | None = None) -> dict:
    """One run, timed from outside; of the current tree, or of the worktree `tree` (wall only)."""
    cmd, env = [str(CORNEA)], None
    if tree is not None:
        # named as the console script, so that the package starts its plot worker first as
        # `cornea run` does (plot_process.prestart)
        cmd = [sys.executable, "-c", "import sys; sys.argv[0] = 'cornea'; from cornea_fenicsx.cli import main; "
               "sys.exit(main())"]
        env = {**os.environ, "PYTHONPATH": str(tree / "src")}
        scene = tree / scene.relative_to(ROOT)
    t0 = time.perf_counter()
    subprocess.run([*cmd, "run", str(scene), "-o", str(outdir), "--quiet", *extra], check=True, env=env,
                   cwd=tree or ROOT)
    wall = time.perf_counter() - t0
    if tree is not None:
        return {"wall_s": wall}
    timings = json.loads((outdir / "summary.json").read_text())["timings_s"]
    return {"wall_s": wall, "start_up_s": wall - timings["total_s"], **{k: timings[k] for k in PARTS[1:]}}


def worktree(rev: str) -> Path:
    sha = subprocess.run(["git", "rev-parse", "--short", rev], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip()
    path = OUT / f"rev-{sha}"
    if not path.exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(path), sha], cwd=ROOT, check=True,
                       capture_output=True)
    # its bytecode too, as `make demo` compiles the current tree's: both then start alike
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(path / "src")], check=True)
    return path


def compare(rev: str, cases: list[str], repeats: int) -> list[dict]:
    """Median wall times of the cases at `rev` and now, outputs on and off, interleaved."""
    tree, rows = worktree(rev), []
    for case in cases:
        scene, extra = CASES[case]
        for t in (tree, None):
            timed_run(scene, extra, OUT / "startup-warm", t)
        walls = {(t, o): [] for t in ("before", "now") for o in ("on", "off")}
        for _ in range(repeats):
            for label, t in (("before", tree), ("now", None)):
                walls[(label, "on")].append(timed_run(scene, extra, OUT / "startup-cmp", t)["wall_s"])
                walls[(label, "off")].append(timed_run(scene, extra + OFF, OUT / "startup-cmp", t)["wall_s"])
        med = {k: statistics.median(v) for k, v in walls.items()}
        shares = {f"{label}_outputs_share": statistics.median(  # (paired, as `measure`)
            1.0 - off / on for on, off in zip(walls[(label, "on")], walls[(label, "off")])) for label in ("before", "now")}
        rows.append({"case": case, "rev": rev, **{f"{a}_{b}_s": med[(a, b)] for a, b in med}, **shares,
                     "speed_up_on": med[("before", "on")] / med[("now", "on")]})
        r = rows[-1]
        print(f"{case:12s} before {r['before_on_s']:.2f} s (outputs off {r['before_off_s']:.2f}, outputs "
              f"{100 * r['before_outputs_share']:.0f} %), now {r['now_on_s']:.2f} s (off {r['now_off_s']:.2f}, "
              f"{100 * r['now_outputs_share']:.0f} %): {r['speed_up_on']:.2f}x")
    return rows


def check_wall(scene: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([str(CORNEA), "check", str(scene)], check=True, capture_output=True)
    return time.perf_counter() - t0


def median_row(runs: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def measure(case: str, repeats: int) -> list[dict]:
    scene, extra = CASES[case]
    timed_run(scene, extra, OUT / "startup-warm")  # JIT and mesh caches warm, files cached
    runs = {"on": [], "off": []}
    for _ in range(repeats):  # interleaved, so a noisy spell hits both alike
        runs["on"].append(timed_run(scene, extra, OUT / f"startup-{case}-on"))
        runs["off"].append(timed_run(scene, extra + OFF, OUT / f"startup-{case}-off"))
    on, off = median_row(runs["on"]), median_row(runs["off"])
    pairs = [1.0 - b["wall_s"] / a["wall_s"] for a, b in zip(runs["on"], runs["off"])]
    q1, _, q3 = statistics.quantiles(pairs, n=4) if len(pairs) > 1 else (pairs * 3)
    share = {"outputs_share": statistics.median(pairs), "outputs_share_q1": q1, "outputs_share_q3": q3}
    return [{"case": case, "outputs": label, **row, **(share if label == "on" else dict.fromkeys(share, 0.0)),
             "repeats": repeats} for label, row in (("on", on), ("off", off))]


def plot(rows: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 0.5 + 0.45 * len(rows)))
    ax = fig.add_axes((0.27, 0.2, 0.70, 0.72))  # (room for "keratoconus, outputs off")
    labels = [f"{r['case']}, outputs {r['outputs']}" for r in rows]
    left = [0.0] * len(rows)
    for part in PARTS:
        widths = [r[part] for r in rows]
        ax.barh(labels, widths, left=left, label=part[:-2].replace("_", "-"))
        left = [a + b for a, b in zip(left, widths)]
    for k, r in enumerate(rows):
        if r["outputs"] == "on":
            ax.text(left[k], k, f"  {r['wall_s']:.2f} s, outputs {100 * r['outputs_share']:.0f} %",
                    va="center", fontsize=7)
    ax.set_xlabel("wall time of `cornea run` (s), median")
    ax.set_xlim(0, 1.25 * max(left))
    ax.legend(fontsize=7, ncol=4, loc="lower right")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES))
    ap.add_argument("--compare", metavar="REV", help="also time the cases at this git revision")
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if args.compare:
        rows = compare(args.compare, args.cases, args.repeats)
        with open(OUT / "startup_compare.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {OUT / 'startup_compare.csv'}")
    rows = []
    for case in args.cases:
        rows += measure(case, args.repeats)
        for r in rows[-2:]:
            print(f"{r['case']:12s} outputs {r['outputs']:3s}: wall {r['wall_s']:.2f} s = "
                  + " + ".join(f"{p[:-2]} {r[p]:.2f}" for p in PARTS)
                  + (f"; outputs {100 * r['outputs_share']:.0f} % of the wall time (quartiles "
                     f"{100 * r['outputs_share_q1']:.0f}-{100 * r['outputs_share_q3']:.0f} %)"
                     if r["outputs"] == "on" else ""))
    check = statistics.median(check_wall(CASES["healthy"][0]) for _ in range(args.repeats))
    print(f"cornea check (imports, validation): {check:.2f} s")
    rows.append({"case": "check", "outputs": "-", "wall_s": check, "start_up_s": check,
                 **{p: 0.0 for p in PARTS[1:]}, "outputs_share": 0.0, "outputs_share_q1": 0.0,
                 "outputs_share_q3": 0.0, "repeats": args.repeats})
    with open(OUT / "startup.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot(rows, FIGURE)
    print(f"wrote {OUT / 'startup.csv'} and {FIGURE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
