"""Benchmark: truss residual and tangent assembly against dolfinx's ECM Jacobian assembly.

For each mesh (N_M, N_L), on the same model and state, the median of a few repeats of

  residual   TrussAssembler.add_residual into the local (ghosted) vector array
  tangent    TrussAssembler.add_tangent into the assembled Jacobian (kernel + COO setValues +
             axpy), split into its stages where the assembler exposes them
  ecm        dolfinx.fem.petsc.assemble_matrix(J, model.forms.jacobian, bcs) + J.assemble()
             (the UFL ECM + follower-pressure Jacobian; J.zeroEntries() is not timed)

Target (issue): the truss tangent takes at most half the ECM assembly time at N_M=52, N_L=5.
Meshes come from the cache (meshes/, or $CORNEA_MESH_CACHE) as `mesh.create` does. Runs under
mpirun too: every time is the maximum over ranks.

    .venv/bin/python benchmarks/truss_assembly.py [--quick] [--sizes 26x3,52x5] [--repeats 5]
"""

from __future__ import annotations

import argparse
import csv
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import cornea_fenicsx  # noqa: F401  (bootstrap before petsc4py / dolfinx)
from mpi4py import MPI
from petsc4py import PETSc

from cornea_fenicsx.geometry.biconic import CorneaGeometry
from cornea_fenicsx.geometry.grid import MeshParameters
from cornea_fenicsx.fem.mesh import create
from cornea_fenicsx.fem.model import CorneaModel
from cornea_fenicsx.fem.parameters import ModelParameters

FULL = [(26, 3), (26, 5), (52, 3), (52, 5), (104, 3), (104, 5)]
QUICK = [(26, 3), (52, 5)]
TARGET = (52, 5)
OUT = Path(__file__).resolve().parent / "out" / "truss_assembly.csv"
COMM = MPI.COMM_WORLD


def parse_sizes(text: str):
    sizes = []
    for item in text.split(","):
        nm, nl = item.lower().split("x")
        sizes.append((int(nm), int(nl)))
    return sizes


def timed(fn, repeats: int, setup=None) -> float:
    """Median wall time of fn() over `repeats` (after one warm-up), maximum over ranks."""
    times = []
    for k in range(repeats + 1):
        if setup is not None:
            setup()
        COMM.barrier()
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        if k:
            times.append(dt)
    return COMM.allreduce(statistics.median(times), op=MPI.MAX)


def state(model, amplitude=1e-3):
    """A small smooth displacement (deterministic in X), so every truss is off λ = 1."""
    X = model.cmesh.grid.nodes[model.dofmap.node_of_dof]
    x, y, z = X.T
    U = amplitude * np.column_stack([np.sin(0.7 * y + 1.3 * z), np.cos(0.5 * x - 0.9 * z),
                                     np.sin(0.3 * x + 0.8 * y + 2.0 * z)])
    model.u.x.array[:] = U.ravel()
    return model.u.x.array


def bench_one(n_m: int, n_l: int, repeats: int) -> dict:
    import dolfinx.fem.petsc as fp

    t0 = time.perf_counter()
    cm = create(CorneaGeometry(), MeshParameters(n_m, n_l, "full"))
    t_mesh = time.perf_counter() - t0
    model = CorneaModel(cm, params=ModelParameters(kind="coupled"))
    tr = model.trusses
    u = state(model)
    J = model.create_matrix()
    x = model.create_vector()
    model.u.x.petsc_vec.copy(x)
    model.jacobian(x, J)                      # sets up the COO layout once
    b = model.create_vector()

    def ecm():
        fp.assemble_matrix(J, model.forms.jacobian, bcs=model.bcs, diag=1.0)
        J.assemble()

    row = {"n_meridian": n_m, "n_layers": n_l, "ranks": COMM.size,
           "nodes": len(cm.grid.nodes), "cells": len(cm.grid.hexes), "dofs": J.getSize()[0],
           "trusses": len(model.trusswork.kind), "mesh_s": COMM.allreduce(t_mesh, op=MPI.MAX)}
    with b.localForm() as bl:
        row["residual_s"] = timed(lambda: tr.add_residual(bl.array, u), repeats)
    row["ecm_s"] = timed(ecm, repeats, setup=J.zeroEntries)
    row["tangent_s"] = timed(lambda: tr.add_tangent(J, u, model.bc_dofs), repeats,
                             setup=J.zeroEntries)
    row.update(tangent_stages(tr, J, u, repeats))
    n = row["trusses"]
    row["residual_trusses_per_s"] = n / row["residual_s"]
    row["tangent_trusses_per_s"] = n / row["tangent_s"]
    row["tangent_over_ecm"] = row["tangent_s"] / row["ecm_s"]
    for obj in (J, x, b):
        obj.destroy()
    return row


def tangent_stages(tr, J, u, repeats: int) -> dict:
    """Kernel / COO setValues / axpy split of add_tangent (after a first add_tangent)."""
    out = {"kernel_s": float("nan"), "coo_set_s": float("nan"), "axpy_s": float("nan")}
    coo = tr.coo
    if coo is None:
        return out
    values_of = tr.coo_values
    out["kernel_s"] = timed(lambda: values_of(u), repeats)
    values = values_of(u)
    out["coo_set_s"] = timed(lambda: coo.setValuesCOO(values, addv=PETSc.InsertMode.INSERT_VALUES),
                             repeats)
    structure = getattr(tr, "axpy_structure", PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
    out["axpy_s"] = timed(lambda: J.axpy(1.0, coo, structure=structure), repeats)
    return out


COLUMNS = [("N_M", "n_meridian", "{:>4d}"), ("N_L", "n_layers", "{:>3d}"),
           ("dofs", "dofs", "{:>7d}"), ("cells", "cells", "{:>6d}"),
           ("trusses", "trusses", "{:>7d}"),
           ("res ms", "residual_s", "{:>7.1f}"), ("res Mtr/s", "residual_trusses_per_s", "{:>9.2f}"),
           ("tan ms", "tangent_s", "{:>7.1f}"), ("tan Mtr/s", "tangent_trusses_per_s", "{:>9.2f}"),
           ("kernel", "kernel_s", "{:>6.1f}"), ("COO", "coo_set_s", "{:>6.1f}"),
           ("axpy", "axpy_s", "{:>6.1f}"),
           ("ECM ms", "ecm_s", "{:>7.1f}"), ("tan/ECM", "tangent_over_ecm", "{:>7.3f}")]
SCALE = {"residual_s": 1e3, "tangent_s": 1e3, "ecm_s": 1e3, "kernel_s": 1e3, "coo_set_s": 1e3,
         "axpy_s": 1e3, "residual_trusses_per_s": 1e-6, "tangent_trusses_per_s": 1e-6}


def format_row(row: dict) -> str:
    cells = []
    for head, key, fmt in COLUMNS:
        value = row[key] * SCALE.get(key, 1)
        width = max(len(head), len(fmt.format(value)))
        cells.append(fmt.format(value).rjust(width))
    return " ".join(cells)


def header() -> str:
    widths = []
    for head, key, fmt in COLUMNS:
        sample = fmt.format(0 if "d}" in fmt else 0.0)
        widths.append(head.rjust(max(len(head), len(sample))))
    return " ".join(widths)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"only {QUICK}")
    parser.add_argument("--sizes", type=parse_sizes, help="comma-separated N_MxN_L, e.g. 26x3,52x5")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    sizes = args.sizes or (QUICK if args.quick else FULL)

    rows = []
    if COMM.rank == 0:
        print(f"truss assembly vs ECM Jacobian assembly, {COMM.size} rank(s), "
              f"median of {args.repeats}; times in ms (kernel/COO/axpy: stages of the tangent)")
        print(header(), flush=True)
    for n_m, n_l in sizes:
        row = bench_one(n_m, n_l, args.repeats)
        rows.append(row)
        if COMM.rank == 0:
            print(format_row(row), flush=True)

    if COMM.rank == 0:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {args.out}")
        for row in rows:
            if (row["n_meridian"], row["n_layers"]) == TARGET:
                ok = row["tangent_over_ecm"] <= 0.5
                print(f"target N_M={TARGET[0]}, N_L={TARGET[1]}: tangent/ECM = "
                      f"{row['tangent_over_ecm']:.3f} ({'met' if ok else 'MISSED'}, limit 0.5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
