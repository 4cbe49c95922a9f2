"""The `cornea` command line. Exit status: 0 success, 2 invalid input, 3 a failed solve."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from pathlib import Path

from .errors import InputError, SolverFailure
from .unload import add_unload_args, cmd_unload

EXIT_INPUT, EXIT_SOLVE, EXIT_INTERRUPTED = 2, 3, 130


def _interrupted():
    from .job import Interrupted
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
    from . import mesh as mesh_mod
    from .geometry import CorneaGeometry
    from .grid import MeshParameters, build_grid
    from .microstructure import build_trusswork

    geo_kw = {} if args.thickness is None else {"central_thickness_mm": args.thickness}
    try:
        geometry = CorneaGeometry(**geo_kw)
    except InputError as err:
        raise InputError("--thickness" if err.field == "central_thickness_mm" else err.field, err.allowed)
    try:
        params = MeshParameters(args.n_meridian, args.n_layers, args.symmetry)
    except InputError as err:
        raise InputError("--" + err.field.replace("_", "-"), err.allowed)
    grid = build_grid(geometry, params)
    report = mesh_mod.mesh_report(grid, geometry)
    report["trusses"] = build_trusswork(grid).counts
    if args.output is not None:
        mesh_mod.write_msh(grid, args.output)
        report["msh"] = str(args.output)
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
    from .scene import load_scene

    scene = load_scene(args.scene, args.set)
    print(f"{args.scene}: valid ({scene.model.kind}, {scene.describe_mesh()}, {scene.solver.method})")
    return 0


def cmd_run(args) -> int:
    from mpi4py import MPI
    from .job import Job
    from .scene import load_scene

    from .job import read_restart

    scene = load_scene(args.scene, args.set)
    restart = None if args.restart is None else read_restart(args.restart, scene)
    outdir = args.output or args.restart or Path("results") / args.scene.stem
    if "auto" in (scene.mesh.symmetry, scene.mesh.resolution) and MPI.COMM_WORLD.rank == 0 and not args.quiet:
        print(f"mesh: {scene.describe_mesh()}")
    summary = Job(scene, outdir, MPI.COMM_WORLD, quiet=args.quiet, restart=restart).run()
    if MPI.COMM_WORLD.rank == 0 and not args.quiet:
        last = summary["steps"][-1]
        print(f"{last['iop_mmHg']:g} mmHg: apex displacement {last['apex_displacement_mm']:.6f} mm; "
              f"results in {outdir}")
    return 0


def cmd_export(args) -> int:
    from .export import model_arrays
    from .output import write_npz
    from .scene import load_scene

    scene = load_scene(args.scene, args.set)
    if args.output.suffix != ".npz":
        raise InputError("-o", f"must name a .npz file (got {args.output})")
    write_npz(args.output, **model_arrays(scene))
    return 0


def _add_calibrate_args(p):
    _add_scene_arg(p)
    p.add_argument("--data", type=Path, required=True, help="CSV with columns iop_mmHg,apex_mm[,sd_mm]")
    p.add_argument("--fit", required=True, help="comma-separated parameters: k1,k2,epsilon,mu1,bulk or dotted scene keys")
    p.add_argument("-o", "--output", type=Path, default=None, help="output directory (default results/<scene>-calibration)")
    p.add_argument("--max-evaluations", type=int, default=200, help="model solves allowed")


def cmd_calibrate(args) -> int:
    from mpi4py import MPI
    from . import calibration as cal
    from .output import atomic_write_text, write_json
    from .scene import load_scene, scene_to_toml

    scene = load_scene(args.scene, args.set)
    data = cal.read_curve_csv(args.data)
    names = [n.strip() for n in args.fit.split(",") if n.strip()]
    if not names:
        raise InputError("--fit", "name at least one parameter")
    cal.resolve_names(scene, names)
    if args.max_evaluations < 1:
        raise InputError("--max-evaluations", "must be >= 1")
    result = cal.calibrate(scene, data, names, MPI.COMM_WORLD, args.max_evaluations)
    if MPI.COMM_WORLD.rank == 0:
        outdir = args.output or Path("results") / f"{args.scene.stem}-calibration"
        write_json(outdir / "calibration.json", result.as_dict())
        atomic_write_text(outdir / "fitted-scene.toml", scene_to_toml(scene.with_values(result.fitted)))
        cal.plot_fit(outdir / "fit.png", data, result)
        for key in result.keys:
            lo, hi = result.ci95[key]
            print(f"{key} = {result.fitted[key]:.6g}  (95 % CI {lo:.6g} .. {hi:.6g}; start {result.initial[key]:.6g})")
        print(f"rms residual {np.sqrt(np.mean(result.residuals**2)):.3g} mm after {result.evaluations} solves; "
              f"results in {outdir}")
    return 0


COMMANDS = {
    "mesh": (cmd_mesh, _add_mesh_args, "build the hexahedral cornea mesh and report it"),
    "check": (cmd_check, _add_scene_arg, "validate a scene file"),
    "run": (cmd_run, _add_run_args, "solve a scene and write its results"),
    "export": (cmd_export, _add_export_args, "write the discretised model as arrays (.npz)"),
    "calibrate": (cmd_calibrate, _add_calibrate_args, "fit material parameters to an IOP-apex curve"),
    "unload": (cmd_unload, add_unload_args, "find the stress-free geometry of a measured (loaded) one"),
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


if __name__ == "__main__":
    sys.exit(main())
