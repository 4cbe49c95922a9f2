"""The `cornea` command line. Exit status: 0 success, 2 invalid input, 3 a failed solve."""

from __future__ import annotations

import argparse
import json
import os
import sys

from pathlib import Path

from .errors import InputError, SolverFailure
from .workflows import commands

EXIT_INPUT, EXIT_SOLVE, EXIT_INTERRUPTED = 2, 3, 130


def _interrupted():
    from .workflows.console import Interrupted
    return Interrupted


def _abort_others(err: Exception) -> int:
    """Report an unexpected error; under MPI end every rank (MPI_Abort) instead of hanging."""
    import traceback
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    print(f"cornea: internal error on rank {comm.rank}: {type(err).__name__}: {err}", file=sys.stderr)
    if comm.size > 1:
        traceback.print_exc()
        sys.stderr.flush()
        comm.Abort(1)
    raise err


class _Parser(argparse.ArgumentParser):
    """argparse with errors as one line (naming the argument) and exit status 2."""

    def error(self, message):
        raise InputError(self.prog, message)


def _add_mesh_args(p):
    p.add_argument("--n-meridian", type=int, required=True, help="elements along each principal meridian diameter (N_M >= 2)")
    p.add_argument("--n-layers", type=int, required=True, help="layers through the thickness (odd N_L)")
    p.add_argument("--symmetry", default="full", help="full | half (x >= 0) | quarter (x, y >= 0)")
    p.add_argument("--thickness", type=float, default=None, help="central thickness, mm (default Table 1: 0.57)")
    p.add_argument("-o", "--output", type=Path, default=None, help="write the mesh to FILE.msh")
    p.add_argument("--json", action="store_true", help="print one JSON object describing the mesh")


def cmd_mesh(args) -> int:
    report = commands.mesh(args.n_meridian, args.n_layers, args.symmetry, args.thickness, args.output)
    if args.json:
        print(json.dumps(report))
    else:
        for key, value in report.items():
            print(f"{key:>22}: {value}")
    return 0


def _add_scene_arg(p):
    p.add_argument("scene", type=Path, help="scene file (TOML)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (repeatable), e.g. --set mesh.n_meridian=20")


def _add_run_args(p):
    _add_scene_arg(p)
    p.add_argument("-o", "--output", type=Path, default=None, help="output directory (default results/<scene name>)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--restart", type=Path, default=None, metavar="DIR",
                   help="resume from DIR/restart.npz (the last converged level); output to DIR unless -o")


def _add_export_args(p):
    _add_scene_arg(p)
    p.add_argument("-o", "--output", type=Path, required=True, help="model.npz to write")


def cmd_check(args) -> int:
    print(commands.check(args.scene, args.set))
    return 0


def cmd_run(args) -> int:
    from mpi4py import MPI

    summary, outdir = commands.run(args.scene, args.set, args.output, args.restart, args.quiet, MPI.COMM_WORLD)
    if MPI.COMM_WORLD.rank == 0 and summary["status"] == "limit-load":
        limit, target = summary["path"]["limit_load"], summary["path"]["target_iop_mmHg"]
        print(f"limit load {limit['iop_mmHg']:.4f} mmHg at apex displacement {limit['apex_displacement_mm']:.4f} mm "
              f"(arc step {limit['step']}): the target {target:g} mmHg lies beyond it; results in {outdir}")
    elif MPI.COMM_WORLD.rank == 0 and summary["status"] == "critical-damage":
        p = summary["damage_progression"]
        print(f"equilibrium lost as the damage grew at {p['iop_mmHg']:g} mmHg: stable up to d_max = "
              f"{p['critical_d_max']:.4f}, not at {p['not_reached_d_max']:.4f}; results in {outdir}")
    elif MPI.COMM_WORLD.rank == 0 and not args.quiet:
        last = summary["steps"][-1]
        print(f"{last['iop_mmHg']:g} mmHg: apex displacement {last['apex_displacement_mm']:.6f} mm; "
              f"results in {outdir}")
    return 0


def cmd_export(args) -> int:
    commands.export(args.scene, args.set, args.output)
    return 0


def _add_calibrate_args(p):
    _add_scene_arg(p)
    p.add_argument("--data", type=Path, required=True, help="CSV with columns iop_mmHg,apex_mm[,sd_mm]")
    p.add_argument("--fit", required=True, help="comma-separated parameters: k1,k2,epsilon,mu1,bulk or dotted scene keys")
    p.add_argument("-o", "--output", type=Path, default=None, help="output directory (default results/<scene>-calibration)")
    p.add_argument("--max-evaluations", type=int, default=200, help="model solves allowed")


def cmd_calibrate(args) -> int:
    from mpi4py import MPI

    commands.calibrate(args.scene, args.set, args.data, args.fit, args.output, args.max_evaluations,
                       MPI.COMM_WORLD)
    return 0


def _add_measured_scene_args(p, scene_help: str, suffix: str) -> None:
    """The scene of a measured (loaded) eye, --set, -o DIR (default results/<scene>-<suffix>)
    and the unloading's tolerance and iterations: `cornea unload` and `cornea treat`."""
    p.add_argument("scene", type=Path, help=f"scene file (TOML){scene_help}; its geometry is the measured one "
                   "at its last IOP level")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (repeatable)")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help=f"output directory (default results/<scene name>-{suffix})")
    p.add_argument("--tolerance-um", type=float, default=1.0,
                   help="unloading converged when every anterior and posterior node is this close to the "
                   "measured shape after pressurisation (um, default 1)")
    p.add_argument("--max-iterations", type=int, default=30, help="unloading's reference updates allowed")


def _add_unload_args(p) -> None:
    _add_measured_scene_args(p, "", "unload")
    p.add_argument("--acceleration", default="anderson", help="anderson | aitken | none")
    p.add_argument("--memory", type=int, default=5, help="Anderson memory (residuals kept)")
    p.add_argument("--quiet", action="store_true", help="no per-iteration lines")


def cmd_unload(args) -> int:
    """Exit 0 converged, 2 invalid input, 3 a forward solve failed or the fixed point did not
    converge (the outputs are written either way when there is a result)."""
    from mpi4py import MPI

    commands.unload(args.scene, args.set, args.output, args.tolerance_um, args.max_iterations,
                    args.acceleration, args.memory, args.quiet, MPI.COMM_WORLD)
    return 0


def _add_treat_args(p) -> None:
    _add_measured_scene_args(p, " with [crosslinking] and/or [surgery]", "treat")
    p.add_argument("--no-unload", action="store_true",
                   help="the scene's reference is already stress-free (e.g. cornea unload's unloaded-scene.toml)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def cmd_treat(args) -> int:
    """Exit 0 done, 2 invalid input (a bad treatment too), 3 a failed solve or unload."""
    from mpi4py import MPI

    summary, outdir = commands.treat(args.scene, args.set, args.output, not args.no_unload, args.tolerance_um,
                                     args.max_iterations, args.quiet, MPI.COMM_WORLD)
    if MPI.COMM_WORLD.rank == 0 and not args.quiet:
        block = summary["treatment"]
        text = (f"{block['iop_mmHg']:g} mmHg, {' + '.join(block['kinds'])}: apex displacement "
                f"{block['apex_displacement_mm']['pre']:.4f} -> {block['apex_displacement_mm']['post']:.4f} mm")
        if "kmax" in block:
            text += f", Kmax {block['kmax']['pre']['power_D']:.2f} -> {block['kmax']['post']['power_D']:.2f} D"
        if "prk" in block:
            prk = block["prk"]
            text += (f", central power change {prk['achieved_keratometric_D']:+.2f} D (intended "
                     f"{prk['intended_keratometric_D']:+.2f} D keratometric)")
        print(text + f"; results in {outdir}")
    return 0


COMMANDS = {
    "mesh": (cmd_mesh, _add_mesh_args, "build the hexahedral cornea mesh and report it"),
    "check": (cmd_check, _add_scene_arg, "validate a scene file"),
    "run": (cmd_run, _add_run_args, "solve a scene and write its results"),
    "export": (cmd_export, _add_export_args, "write the discretised model as arrays (.npz)"),
    "calibrate": (cmd_calibrate, _add_calibrate_args, "fit material parameters to an IOP-apex curve"),
    "unload": (cmd_unload, _add_unload_args, "find the stress-free geometry of a measured (loaded) one"),
    "treat": (cmd_treat, _add_treat_args, "unload, treat (cross-linking, PRK), reload and compare"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="cornea", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (_, add_args, help_text) in COMMANDS.items():
        add_args(sub.add_parser(name, help=help_text))
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command][0](args)
    except InputError as err:
        print(f"cornea: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except SolverFailure as err:
        print(f"cornea: solve failed: {err}", file=sys.stderr)
        return EXIT_SOLVE
    except _interrupted() as err:
        print("cornea: interrupted: state saved after the last converged level; "
              "resume with --restart DIR", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # noqa: BLE001  (an error on one rank must not leave the others hanging)
        return _abort_others(err)


def entry() -> None:
    """The `cornea` console script: `main`, then the process ends at once (`end_process`),
    unless a profiler or a coverage tool watches it: they write their results at exit."""
    status = main()
    if _observed():
        sys.exit(status)
    end_process(status)


def _observed() -> bool:
    """Whether a profiler, a tracer or a sys.monitoring tool (ids 0-5) is attached."""
    monitoring = getattr(sys, "monitoring", None)
    return (sys.getprofile() is not None or sys.gettrace() is not None
            or (monitoring is not None and any(monitoring.get_tool(k) for k in range(6))))


def end_process(status: int) -> None:
    """Flush, finalise PETSc and MPI, and end the process without Python's own tear-down.

    Every result is written, closed and renamed by the time `main` returns. What the tear-down
    would add is freeing the model's dolfinx and PETSc objects one by one: ~0.13 s of every run
    (docs/performance.md). PETSc's finalisation still runs (so `-log_view` prints) and so does
    MPI's (so mpirun sees every rank end cleanly)."""
    sys.stdout.flush()
    sys.stderr.flush()
    petsc = sys.modules.get("petsc4py.PETSc")
    if petsc is not None:
        petsc._finalize()  # what petsc4py's own exit hook calls
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is not None and mpi.Is_initialized() and not mpi.Is_finalized():
        mpi.Finalize()
    os._exit(status)


if __name__ == "__main__":
    entry()
