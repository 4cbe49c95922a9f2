"""The workflows behind the `cornea` subcommands, one function each (the CLI parses arguments
and maps errors to exit status; everything else is here). Scenes are read with
`scene_io.load_scene` and checked against the machine's memory (`memory.py`) by `_scene`,
before anything is allocated; `check` loads neither dolfinx nor petsc4py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputError, SolverFailure
from .memory import check_grid_memory, check_scene_memory, choose_linear_solver
from .scene_io import load_scene, scene_to_toml


def _scene(scene_path: Path, overrides, comm=None):
    """(scene, memory check): the validated scene, refused with InputError when its solve would
    not fit in this machine's memory (on every rank of `comm` alike)."""
    scene = load_scene(scene_path, overrides)
    return scene, check_scene_memory(scene, comm)


def check(scene_path: Path, overrides) -> str:
    """The one line `cornea check` prints for a valid scene."""
    scene, memory = _scene(scene_path, overrides)
    method = scene.solver.method
    if method == "newton":
        choice = choose_linear_solver(scene)
        method += f" + {choice.linear_solver}" + (f" ({choice.why})" if choice.why.startswith("auto") else "")
    return f"{scene_path}: valid ({scene.model.kind}, {scene.describe_mesh()}, {method}; {memory.describe()})"


def mesh(n_meridian, n_layers, symmetry, thickness_mm=None, output: Path | None = None) -> dict:
    """`cornea mesh`: the report of the grid (and its .msh written to `output` if given)."""
    from ..fem.mesh import mesh_report, write_msh
    from ..geometry.biconic import CorneaGeometry
    from ..geometry.grid import MeshParameters, build_grid
    from ..microstructure.trusswork import build_trusswork

    geo_kw = {} if thickness_mm is None else {"central_thickness_mm": thickness_mm}
    try:
        geometry = CorneaGeometry(**geo_kw)
    except InputError as err:
        raise InputError("--thickness" if err.field == "central_thickness_mm" else err.field, err.allowed)
    try:
        params = MeshParameters(n_meridian, n_layers, symmetry)
    except InputError as err:
        raise InputError("--" + err.field.replace("_", "-"), err.allowed)
    check_grid_memory(n_meridian, n_layers, symmetry)
    grid = build_grid(geometry, params)
    report = mesh_report(grid, geometry)
    report["trusses"] = build_trusswork(grid).counts
    if output is not None:
        write_msh(grid, output)
        report["msh"] = str(output)
    return report


def run(scene_path: Path, overrides, outdir: Path | None, restart_dir: Path | None, quiet: bool, comm):
    """`cornea run`: (summary, output directory); prints the chosen mesh when 'auto' chose it."""
    from ..results.plot_worker import start_plotter

    scene, _ = _scene(scene_path, overrides, comm)
    # the plot worker starts before this process imports dolfinx (with .run): it has imported
    # matplotlib by the time the reference maps are known
    plotter = start_plotter(comm.rank == 0 and scene.output.plots, comm.size)
    try:
        from .run import Job, read_restart

        restart = None if restart_dir is None else read_restart(restart_dir, scene)
        outdir = outdir or restart_dir or Path("results") / scene_path.stem
        if "auto" in (scene.mesh.symmetry, scene.mesh.resolution) and comm.rank == 0 and not quiet:
            print(f"mesh: {scene.describe_mesh()}")
        job = Job(scene, outdir, comm, quiet=quiet, restart=restart, plotter=plotter)
    except BaseException:
        if plotter is not None:
            plotter.abort()
        raise
    return job.run(), outdir


def export(scene_path: Path, overrides, output: Path) -> None:
    """`cornea export`: the discretised model as arrays (docs/export.md)."""
    from ..results.export import model_arrays
    from ..results.files import write_npz
    from .reference import scene_geometry

    scene = load_scene(scene_path, overrides)
    if output.suffix != ".npz":
        raise InputError("-o", f"must name a .npz file (got {output})")
    mesh = scene.resolved_mesh
    check_grid_memory(mesh.n_meridian, mesh.n_layers, mesh.symmetry)
    write_npz(output, **model_arrays(scene_geometry(scene), mesh))


def calibrate(scene_path: Path, overrides, data_path: Path, fit: str, outdir: Path | None,
              max_evaluations: int, comm) -> None:
    """`cornea calibrate`: fit, write calibration.json, fitted-scene.toml and fit.png (rank 0)."""
    from ..results.files import atomic_write_text, write_json
    from ..results.plots import plot_fit
    from . import calibration as cal

    scene, _ = _scene(scene_path, overrides, comm)
    data = cal.read_curve_csv(data_path)
    names = [n.strip() for n in fit.split(",") if n.strip()]
    if not names:
        raise InputError("--fit", "name at least one parameter")
    cal.resolve_names(scene, names)
    if max_evaluations < 1:
        raise InputError("--max-evaluations", "must be >= 1")
    result = cal.calibrate(scene, data, names, comm, max_evaluations)
    if comm.rank != 0:
        return
    outdir = outdir or Path("results") / f"{scene_path.stem}-calibration"
    write_json(outdir / "calibration.json", result.as_dict())
    atomic_write_text(outdir / "fitted-scene.toml", scene_to_toml(scene.with_values(result.fitted)))
    plot_fit(outdir / "fit.png", data, result)
    for key in result.keys:
        lo, hi = result.ci95[key]
        print(f"{key} = {result.fitted[key]:.6g}  (95 % CI {lo:.6g} .. {hi:.6g}; start {result.initial[key]:.6g})")
    print(f"rms residual {np.sqrt(np.mean(result.residuals**2)):.3g} mm after {result.evaluations} solves; "
          f"results in {outdir}")


def unload(scene_path: Path, overrides, outdir: Path | None, tolerance_um: float, max_iterations: int,
           acceleration: str, memory: int, quiet: bool, comm) -> None:
    """`cornea unload`: SolverFailure if a forward solve failed or the fixed point did not
    converge (the outputs are written either way when there is a result)."""
    from ..fem.mesh import create
    from .reference import scene_geometry
    from .unload import accelerator, unload as find_unloaded
    from .unload_outputs import write_outputs

    scene, _ = _scene(scene_path, overrides, comm)
    if not (math.isfinite(tolerance_um) and tolerance_um > 0):
        raise InputError("--tolerance-um", f"must be a positive number (got {tolerance_um})")
    if max_iterations < 0:
        raise InputError("--max-iterations", f"must be >= 0 (got {max_iterations})")
    accelerator(acceleration, memory)
    outdir = outdir or Path("results") / f"{scene_path.stem}-unload"
    verbose = comm.rank == 0 and not quiet
    cmesh = create(scene_geometry(scene), scene.resolved_mesh, comm)

    def report(rec):
        if verbose:
            print(f"forward solve {rec['forward_solve']} ({rec['step']}): max surface mismatch "
                  f"{rec['max_surface_mismatch_mm'] * 1e3:.4g} um", flush=True)

    result = find_unloaded(scene, comm, tolerance_mm=tolerance_um * 1e-3, max_iterations=max_iterations,
                           acceleration=acceleration, memory=memory, on_iteration=report, cmesh=cmesh)
    if comm.rank == 0:
        write_outputs(outdir, scene, result, cmesh.grid)
    comm.barrier()
    if not result.converged:
        raise SolverFailure(f"unload did not converge in {result.iterations} iterations (max surface "
                            f"mismatch {result.mismatch_mm[-1] * 1e3:.4g} um > {tolerance_um:g} um); "
                            f"the last reference is in {outdir}")
    if verbose:
        print(f"unloaded at {result.iop_mmHg:g} mmHg in {result.iterations} iterations (max surface "
              f"mismatch {result.mismatch_mm[-1] * 1e3:.3g} um); results in {outdir}")


def treat(scene_path: Path, overrides, outdir: Path | None, unload: bool, tolerance_um: float,
          max_iterations: int, quiet: bool, comm):
    """`cornea treat`: (summary on rank 0, output directory). Unload, treat, reload, compare
    (workflows/treat.py)."""
    from .treat import TreatSettings, check_treatable, treat as run_treatment

    scene, _ = _scene(scene_path, overrides, comm)
    check_treatable(scene)
    if not (math.isfinite(tolerance_um) and tolerance_um > 0):
        raise InputError("--tolerance-um", f"must be a positive number (got {tolerance_um})")
    if max_iterations < 0:
        raise InputError("--max-iterations", f"must be >= 0 (got {max_iterations})")
    outdir = outdir or Path("results") / f"{scene_path.stem}-treat"
    settings = TreatSettings(unload=unload, tolerance_mm=tolerance_um * 1e-3, max_iterations=max_iterations,
                             quiet=quiet)
    return run_treatment(scene, outdir, comm, settings), outdir
