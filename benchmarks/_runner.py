"""Shared by benchmarks/pareto.py and benchmarks/stability.py: one `cornea run` as a subprocess,
timed from outside, with its peak memory and its summary.json.

Each run is `cornea run SCENE -o DIR --quiet --set ...` (under `mpirun -n R` for R > 1) with
`output.fields`, `output.plots` and `output.clinical` off, so the time is the solve's (mesh from
the cache, model construction, JIT from the cache, the IOP ramp and summary/curve/solution
files), not the output's.

  wall_s        wall time around the subprocess (Python start-up and imports included)
  cpu_s         user + system CPU time of the run, summed over ranks (steadier than wall time
                on a shared machine; with R ranks it is about R x wall)
  ramp_s        the sum of the levels' own wall times in summary.json (the solve alone)
  peak_rss_mb   peak resident memory: per process by `/usr/bin/time -f "%M %U %S"` (each MPI rank wrapped
                separately, so the value is the sum of the ranks' peaks), else by a small
                Python wrapper reading resource.getrusage(RUSAGE_CHILDREN).ru_maxrss
  peak_rss_max_rank_mb   the largest single rank's peak

A run gets its own process group and is killed as a whole (mpirun and ranks) on timeout:
status "timeout" (always a bug worth reporting: a run must end by itself).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = ROOT / ".venv" / "bin"
CORNEA = VENV_BIN / "cornea"
MPIRUN = VENV_BIN / "mpirun"
PYTHON = VENV_BIN / "python"
TIME = Path("/usr/bin/time")
OUTPUT_OFF = ["output.fields=false", "output.plots=false", "output.clinical=false"]

# wraps one process (one rank) and writes its peak RSS (KB) to "$0.$PMI_RANK"
_RUSAGE_WRAPPER = ("import resource, subprocess, sys, os\n"
                   "rc = subprocess.call(sys.argv[2:], close_fds=False)  # keep the PMI socket\n"
                   "open(sys.argv[1] + '.' + os.environ.get('PMI_RANK', '0'), 'w').write("
                   "'%d %.2f %.2f' % (lambda r: (r.ru_maxrss, r.ru_utime, r.ru_stime))("
                   "resource.getrusage(resource.RUSAGE_CHILDREN)))\n"
                   "sys.exit(rc)\n")


def memory_probe() -> str:
    return "/usr/bin/time" if TIME.exists() else "getrusage"


def _wrapped(cmd: list[str], memfile: Path) -> list[str]:
    """cmd wrapped so that the process writes its peak RSS (KB) to memfile.<rank>."""
    if TIME.exists():
        # sh expands $PMI_RANK (set by MPICH's hydra for each rank; unset serially -> 0)
        return ["sh", "-c", 'exec /usr/bin/time -f "%M %U %S" -o "$0.${PMI_RANK:-0}" "$@"', str(memfile), *cmd]
    return [str(PYTHON), "-c", _RUSAGE_WRAPPER, str(memfile), *cmd]


def _peak_rss(memfile: Path) -> tuple[float, float, float]:
    """(sum over ranks of the peak RSS in MB, the largest rank's, CPU seconds summed over ranks)."""
    values, cpu = [], 0.0
    for f in memfile.parent.glob(memfile.name + ".*"):
        text = f.read_text().strip().splitlines()
        # /usr/bin/time writes "Command exited with non-zero status N" before the values on failure
        for line in reversed(text):
            parts = line.split()
            try:
                kb, user, system = int(parts[0]), float(parts[1]), float(parts[2])
            except (ValueError, IndexError):
                continue
            values.append(kb / 1024.0)
            cpu += user + system
            break
    if not values:
        return float("nan"), float("nan"), float("nan")
    return sum(values), max(values), cpu


LAST_CONVERGED = re.compile(r"last converged ([-+0-9.eE]+) mmHg")
SOLVER_REASON = re.compile(r"solver reason: (.*)\)")


def run_cornea(scene: Path, overrides: list[str], outdir: Path, ranks: int = 1,
               timeout_s: float = 600.0) -> dict:
    """Run one scene; return status, exit code, times, memory, and the summary's essentials."""
    outdir = Path(outdir)
    shutil.rmtree(outdir, ignore_errors=True)
    outdir.mkdir(parents=True)
    memfile = outdir / "peak_rss_kb"
    sets = [a for o in OUTPUT_OFF + list(overrides) for a in ("--set", o)]
    cmd = _wrapped([str(CORNEA), "run", str(scene), "-o", str(outdir), "--quiet", *sets], memfile)
    if ranks > 1:
        cmd = [str(MPIRUN), "-n", str(ranks), *cmd]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, cwd=ROOT)
    timed_out = False
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        timed_out = True
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            stdout, stderr = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            stdout, stderr = proc.communicate()
    wall = time.perf_counter() - t0
    rss, rss_max, cpu = _peak_rss(memfile)
    res = {"exit": proc.returncode, "wall_s": wall, "cpu_s": cpu, "peak_rss_mb": rss,
           "peak_rss_max_rank_mb": rss_max,
           "command": " ".join(_display(cmd_for_user(scene, overrides, outdir, ranks)))}
    summary = None
    try:
        summary = json.loads((outdir / "summary.json").read_text())
    except (OSError, ValueError):
        pass
    steps = summary["steps"] if summary else []
    res.update({
        "summary_status": summary["status"] if summary else "",
        "failure": (summary or {}).get("failure") or "",
        "levels_done": len(steps),
        "iop_reached": steps[-1]["iop_mmHg"] if steps else 0.0,
        "apex_mm": steps[-1]["apex_displacement_mm"] if steps else float("nan"),
        "iterations": sum(s["iterations"] for s in steps),
        "substeps": sum(s["substeps"] for s in steps),
        "cutbacks": sum(s["cutbacks"] for s in steps),
        "ramp_s": sum(s["wall_s"] for s in steps),
        "summary_wall_s": summary["wall_s"] if summary else float("nan"),
        "dofs": summary["mesh"]["dofs"] if summary else 0,
        "steps": steps,
    })
    m = LAST_CONVERGED.search(res["failure"])
    res["last_converged_mmHg"] = float(m.group(1)) if m else res["iop_reached"]
    m = SOLVER_REASON.search(res["failure"])
    res["reason"] = m.group(1) if m else ""
    tail = stderr.strip().splitlines()[-3:] if stderr else []
    res["stderr_tail"] = " | ".join(tail)
    res["traceback"] = "Traceback" in (stderr or "") or "internal error" in (stderr or "")
    if timed_out:
        res["status"] = "timeout"
    elif res["traceback"] or proc.returncode not in (0, 2, 3, 130):
        res["status"] = "crash"
    elif proc.returncode == 0:
        res["status"] = "ok"
    elif proc.returncode == 3:
        res["status"] = "failed"
    elif proc.returncode == 2:
        res["status"] = "bad-input"
    else:
        res["status"] = "interrupted"
    return res


def cmd_for_user(scene: Path, overrides: list[str], outdir: Path, ranks: int) -> list[str]:
    """The command to reproduce a run by hand (from the repository root)."""
    sets = [a for o in OUTPUT_OFF + list(overrides) for a in ("--set", o)]
    base = [".venv/bin/cornea", "run", os.path.relpath(scene, ROOT), "-o", str(outdir), "--quiet", *sets]
    return ([".venv/bin/mpirun", "-n", str(ranks)] if ranks > 1 else []) + base


def _display(args: list[str]) -> list[str]:
    import shlex
    return [shlex.quote(a) for a in args]


def warm_meshes(specs: list[tuple[str, int, int, str]]) -> None:
    """Build every (scene, N_M, N_L, symmetry) mesh into the cache before timing anything."""
    code = ("import sys, json\n"
            "import cornea_fenicsx\n"
            "from mpi4py import MPI\n"
            "from cornea_fenicsx.workflows.scene_io import load_scene\n"
            "from cornea_fenicsx.fem.mesh import create\n"
            "from cornea_fenicsx.workflows.reference import scene_geometry\n"
            "for scene, nm, nl, sym in json.loads(sys.argv[1]):\n"
            "    s = load_scene(scene, [f'mesh.n_meridian={nm}', f'mesh.n_layers={nl}', f'mesh.symmetry=\"{sym}\"'])\n"
            "    create(scene_geometry(s), s.resolved_mesh, MPI.COMM_SELF)\n")
    subprocess.run([str(PYTHON), "-c", code, json.dumps(sorted(set(specs)))], check=True, cwd=ROOT)


def warm_jit(jobs: list[tuple[Path, list[str]]], workdir: Path) -> None:
    """Tiny runs (N_M=4, one small level) that put every form variant into the FFCx cache."""
    for k, (scene, overrides) in enumerate(jobs):
        run_cornea(scene, list(overrides) + ["mesh.n_meridian=4", "loading.iop_mmHg=[1.0]"],
                   workdir / f"warm{k}", timeout_s=300)


def write_notes_csv(path: Path, rows: list[dict], columns: list[str], notes: list[str]) -> None:
    """CSV with leading '# ' note lines (what the columns mean), written atomically."""
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as fh:
        fh.write("".join(f"{n}\n" for n in notes))
        w = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def read_notes_csv(path: Path, ints: tuple, floats: tuple) -> list[dict]:
    """The rows of a write_notes_csv file, the named columns converted (blank: 0 / NaN)."""
    import csv
    import math

    with open(path) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    for r in rows:
        for k in ints:
            r[k] = int(r[k]) if r[k] not in ("", "None") else 0
        for k in floats:
            r[k] = float(r[k]) if r[k] != "" else math.nan
    return rows


def finish(rows: list[dict], csv_path: Path, png_path: Path, write_csv, print_table, plot) -> int:
    """Write the CSV, print the table, draw the chart; exit status 1 if any run crashed or
    timed out (a run must end by itself with exit status 0 or 3), else 0."""
    write_csv(rows, csv_path)
    print_table(rows)
    plot(rows, png_path)
    print(f"\nwrote {csv_path} and {png_path}")
    return 0 if all(r["status"] in ("ok", "failed") for r in rows) else 1


def progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def print_bugs(rows: list[dict], name) -> None:
    """The runs that must not happen (a timeout, a crash, input refused), each with the command
    that reproduces it; name(row) labels a run."""
    for r in rows:
        if r["status"] in ("timeout", "crash", "bad-input"):
            print(f"\nBUG? {name(r)}: {r['status']} (exit {r['exit']}) after {r['wall_s']:.0f} s: "
                  f"{r['failure'] or r.get('stderr_tail', '')}\n  reproduce: {r['command']}")


def merge_csv(path: Path, rows: list[dict], fields: list[str], key) -> list[dict]:
    """The CSV's existing rows with those of the cases just run (same `key(row)`) replaced and
    the new ones appended, so re-running some cases keeps the others; written atomically."""
    import csv

    old = list(csv.DictReader(path.open())) if path.exists() else []
    new = {key(r): r for r in rows}
    merged = [new.pop(key(r), r) for r in old] + list(new.values())
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(merged)
    tmp.replace(path)
    return merged
