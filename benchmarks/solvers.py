"""Benchmark: dynamic relaxation against Newton on the healthy-inflation scene (issue 5 / 8).

For the full model and the quarter model of demos/healthy-inflation.toml (N_M=26, N_L=3,
IOP 0 -> 30 mmHg in 10 levels, clamped limbus) each solver configuration runs the whole ramp
through `job.build_model` / `job.make_solver`, as `cornea run` does, and reports

  wall_s, cpu_s   ramp time (model construction and JIT excluded), wall and process CPU time;
                  on a shared machine CPU time is the steadier of the two
  iterations      Newton or DR iterations summed over the ramp (per level in iterations_per_level)
  mass_assemblies DR fictitious-mass computations (tangent assembly + mass rule)
  apex_rel_err    max over levels of |apex - apex_Newton| / |apex_Newton|
  final_rel_res   ||R||_2 / ||F||_2 at the last level (F the IOP force vector), the tolerance
                  actually reached
  wall_ratio, cpu_ratio   time / the default Newton's time on the same model

CSV to benchmarks/out/solvers.csv (merged: rows of other models/configs from earlier runs are
kept) plus a printed table. Configurations are `name:key=value,...`
overrides of the scene (see CONFIGS); `--configs` picks some by name.

    .venv/bin/python benchmarks/solvers.py [--quick] [--models quarter,full]
                                           [--configs newton,dr-gershgorin] [--steps 10]

--quick runs the quarter model only. Under mpirun times are maxima over ranks. "Equal
tolerance": DR stops at ||R|| <= rtol ||F|| (rtol 1e-8 by default), Newton at ||R|| <= rtol ||R_0||
(1e-10) but, converging quadratically, overshoots to ~1e-13 ||F||: newton-rtol1e-8 and
dr-block-lanczos-rtol1e-12 bracket the comparison; final_rel_res shows what each reached.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py / dolfinx)
from mpi4py import MPI

from cornea_fenicsx.errors import SolverFailure
from cornea_fenicsx.workflows.factories import build_model, make_solver
from cornea_fenicsx.workflows.scene_io import load_scene
from cornea_fenicsx.solvers.stepping import LoadSteppingFailure, ramp

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "demos" / "healthy-inflation.toml"
OUT = Path(__file__).resolve().parent / "out" / "solvers.csv"
COMM = MPI.COMM_WORLD
DR = "solver.method=dynamic-relaxation"

# name -> scene overrides. "newton" is the reference of the ratios and errors.
CONFIGS = {
    "newton": ["solver.method=newton"],
    "newton-nopred": ["solver.method=newton", "solver.predictor=false"],
    "newton-rtol1e-8": ["solver.method=newton", "solver.newton.rtol=1e-8"],
    "dr-gershgorin-nopred": [DR, "solver.predictor=false"],
    "dr-gershgorin": [DR],
    "dr-gershgorin-kinetic": [DR, "solver.dynamic_relaxation.damping=kinetic"],
    "dr-cfl": [DR, "solver.dynamic_relaxation.mass=cfl"],
    "dr-cfl-kinetic": [DR, "solver.dynamic_relaxation.mass=cfl",
                       "solver.dynamic_relaxation.damping=kinetic"],
    "dr-block": [DR, "solver.dynamic_relaxation.mass=block"],
    "dr-block-lanczos": [DR, "solver.dynamic_relaxation.mass=block",
                         "solver.dynamic_relaxation.mass_scale=lanczos"],
    "dr-block-lanczos-reuse": [DR, "solver.dynamic_relaxation.mass=block",
                               "solver.dynamic_relaxation.mass_scale=lanczos",
                               "solver.dynamic_relaxation.mass_per_solve=false"],
    "dr-block-lanczos-rtol1e-12": [DR, "solver.dynamic_relaxation.mass=block",
                                   "solver.dynamic_relaxation.mass_scale=lanczos",
                                   "solver.dynamic_relaxation.rtol=1e-12"],
    "dr-block-lanczos-kinetic": [DR, "solver.dynamic_relaxation.mass=block",
                                 "solver.dynamic_relaxation.mass_scale=lanczos",
                                 "solver.dynamic_relaxation.damping=kinetic"],
}
FIELDS = ["symmetry", "config", "status", "wall_s", "cpu_s", "iterations", "iterations_per_level",
          "mass_assemblies", "apex_rel_err", "final_rel_res", "wall_ratio", "cpu_ratio", "dofs",
          "overrides"]


def run_one(symmetry: str, name: str, steps: int) -> dict:
    overrides = [f"mesh.symmetry={symmetry}", f"loading.steps={steps}", "output.fields=false",
                 "output.plots=false", "solver.dynamic_relaxation.max_iterations=200000"]
    scene = load_scene(SCENE, overrides + CONFIGS[name])
    model = build_model(scene, COMM)
    solver = make_solver(scene, model)
    apex, records = [], []

    def on_level(rec):
        apex.append(model.apex_displacement_mm())
        records.append(rec)

    status = "ok"
    COMM.barrier()
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        ramp(scene.loading.levels(), model.set_iop_mmHg, solver,
             max_cutbacks=scene.solver.max_cutbacks, max_substeps=scene.solver.max_substeps,
             on_level=on_level)
    except (LoadSteppingFailure, SolverFailure) as err:
        status = f"failed: {str(err)[:120]}"
    wall = COMM.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    cpu = COMM.allreduce(time.process_time() - c0, op=MPI.MAX)
    final = float("nan")
    if records:
        b = model.create_vector()
        model.residual(model.u.x.petsc_vec, b)
        final = b.norm() / model.external_force_norm()
        b.destroy()
    return {"symmetry": symmetry, "config": name, "status": status, "wall_s": wall, "cpu_s": cpu,
            "iterations": sum(r.iterations for r in records),
            "iterations_per_level": ";".join(str(r.iterations) for r in records),
            "mass_assemblies": sum(e.get("mass_assemblies", 0) for r in records for e in r.extra),
            "apex": apex, "final_rel_res": final, "dofs": model.V.dofmap.index_map.size_global * 3,
            "overrides": " ".join(CONFIGS[name])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="quarter model only")
    ap.add_argument("--models", default="quarter,full", help="comma-separated: quarter, full")
    ap.add_argument("--configs", default=",".join(CONFIGS), help="comma-separated names")
    ap.add_argument("--steps", type=int, default=10, help="IOP levels to 30 mmHg")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    names = [n for n in args.configs.split(",") if n]
    unknown = set(names) - set(CONFIGS)
    if unknown:
        ap.error(f"unknown configs {sorted(unknown)}; known: {', '.join(CONFIGS)}")
    if "newton" not in names:
        names.insert(0, "newton")
    names.sort(key=lambda n: n != "newton")  # the reference first
    rows = []
    for symmetry in (["quarter"] if args.quick else [m for m in args.models.split(",") if m]):
        ref = None
        for name in names:
            row = run_one(symmetry, name, args.steps)
            if name == "newton":
                ref = row
            n = min(len(row["apex"]), len(ref["apex"]))
            row["apex_rel_err"] = (max(abs(a - b) / abs(b) for a, b in zip(row["apex"][:n], ref["apex"][:n]))
                                   if n else float("nan"))
            row["wall_ratio"] = row["wall_s"] / ref["wall_s"]
            row["cpu_ratio"] = row["cpu_s"] / ref["cpu_s"]
            rows.append(row)
            if COMM.rank == 0:
                print(f"{symmetry:8s} {name:26s} {row['status'][:40]:8s} wall {row['wall_s']:7.2f} s "
                      f"cpu {row['cpu_s']:7.2f} s  it {row['iterations']:6d}  "
                      f"x{row['cpu_ratio']:5.1f} (cpu)", flush=True)
    if COMM.rank == 0:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        # merge: rows of earlier runs (other models / configs) stay, this run's replace theirs
        done = {(r["symmetry"], r["config"]) for r in rows}
        kept = []
        if args.out.exists():
            with open(args.out, newline="") as fh:
                kept = [r for r in csv.DictReader(fh) if (r["symmetry"], r["config"]) not in done]
        with open(args.out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FIELDS, extrasaction="ignore")
            w.writeheader()
            w.writerows(kept + rows)
        print()
        head = f"{'model':8s} {'config':26s} {'status':8s} {'wall s':>8s} {'cpu s':>8s} {'iter':>7s} " \
               f"{'mass':>5s} {'apex err':>9s} {'|R|/|F|':>9s} {'wall/N':>7s} {'cpu/N':>7s}"
        print(head)
        print("-" * len(head))
        for r in rows:
            print(f"{r['symmetry']:8s} {r['config']:26s} {r['status'][:8]:8s} {r['wall_s']:8.2f} "
                  f"{r['cpu_s']:8.2f} {r['iterations']:7d} {r['mass_assemblies']:5d} "
                  f"{r['apex_rel_err']:9.1e} {r['final_rel_res']:9.1e} {r['wall_ratio']:7.2f} "
                  f"{r['cpu_ratio']:7.2f}")
        print(f"\nDR/Newton ratios are against 'newton' (scene defaults) on the same model; "
              f"CSV: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
