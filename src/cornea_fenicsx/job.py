"""`cornea run`: a scene from mesh to results. Output files in DIR (docs/outputs.md):

summary.json, curve.csv, iop_apex.png, si_profile.png, solution.npz, scene.toml (the scene as
run, every key explicit) and fields/ (displacement.bp for ParaView's ADIOS2 reader,
trusses.pvd + trusses_NNN.vtu). After each converged level summary.json, curve.csv and
solution.npz are rewritten, so a failed run keeps the converged steps' results.
"""

from __future__ import annotations

import platform
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from . import output as out
from .errors import SolverFailure
from .mesh import CorneaMesh, create, mesh_report
from .model import CorneaModel
from .scene import Scene, scene_to_toml
from .solvers.stepping import LevelRecord, LoadSteppingFailure, ramp

SUMMARY_SCHEMA = "cornea-fenicsx/summary/1"


def build_model(scene: Scene, comm, cmesh: CorneaMesh | None = None) -> CorneaModel:
    """The scene's model, on its mesh (the biconic, an elevation fit or reference nodes:
    reference.py) or on `cmesh` if given (e.g. a moved mesh, unload.py)."""
    if cmesh is None:
        from .reference import scene_geometry
        cmesh = create(scene_geometry(scene), scene.resolved_mesh, comm)
    return CorneaModel(cmesh, scene.materials, scene.model, limbus=scene.loading.limbus,
                       damage=scene.damage)


def make_solver(scene: Scene, model: CorneaModel, monitor=None):
    if scene.solver.method == "newton":
        from .solvers.newton import NewtonSolver
        return NewtonSolver(model, scene.solver.newton, predictor=scene.solver.predictor)
    from .solvers.relaxation import RelaxationStepSolver
    return RelaxationStepSolver(model, scene.solver.dynamic_relaxation, monitor=monitor,
                                predictor=scene.solver.predictor)


def versions() -> dict:
    import dolfinx
    from petsc4py import PETSc

    return {"cornea_fenicsx": __version__, "dolfinx": dolfinx.__version__,
            "petsc": ".".join(map(str, PETSc.Sys.getVersion())), "python": platform.python_version()}


@dataclass
class Progress:
    """A tqdm bar over the load levels on rank 0 (nothing elsewhere or when quiet)."""

    total: int
    enabled: bool

    def __post_init__(self):
        self.bar = None
        if self.enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=self.total, unit="step", desc="IOP", leave=True)

    def update(self, record: LevelRecord, unit: str):
        if self.bar is not None:
            self.bar.set_postfix_str(f"{record.iop_mmHg:g} mmHg, {record.iterations} {unit}")
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()


RESULT_FILES = ("summary.json", "curve.csv", "iop_apex.png", "si_profile.png", "solution.npz",
                "scene.toml", "restart.npz") + tuple(
    f"{kind}_{label}.png" for kind in ("power_axial", "power_tangential", "pachymetry")
    for label in ("reference", "final"))
INTERRUPT_AFTER_ENV = "CORNEA_TEST_INTERRUPT_AFTER_LEVEL"  # test hook: act as Ctrl-C after level N


class Interrupted(Exception):
    """Ctrl-C (SIGINT) arrived; the run stopped after the last converged level."""


class InterruptFlag:
    """SIGINT sets a flag that every rank checks (collectively) after each converged level, so
    all ranks stop at the same point; a second Ctrl-C interrupts at once."""

    def __init__(self, comm):
        import os
        import signal

        self.comm, self.raised = comm, False
        self.after = int(os.environ.get(INTERRUPT_AFTER_ENV, "0") or 0)
        self._previous = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame):
        import signal

        self.raised = True
        signal.signal(signal.SIGINT, self._previous)

    def check(self, levels_done: int) -> None:
        hook = self.after > 0 and levels_done >= self.after
        if self.comm.allreduce(self.raised or hook, op=_mpi_lor()):
            raise Interrupted()

    def restore(self):
        import signal

        signal.signal(signal.SIGINT, self._previous)


def _mpi_lor():
    from mpi4py import MPI
    return MPI.LOR


def clear_previous_results(outdir: Path) -> None:
    """Remove what an earlier run left in DIR, so a rerun never shows a mix of old and new."""
    for name in RESULT_FILES:
        (outdir / name).unlink(missing_ok=True)
    shutil.rmtree(outdir / "fields", ignore_errors=True)


class Job:
    """One run of a scene into an output directory (optionally resumed from a restart file)."""

    def __init__(self, scene: Scene, outdir: Path, comm, quiet: bool = False, restart=None):
        self.scene, self.outdir, self.comm, self.quiet = scene, Path(outdir), comm, quiet
        self.rank0 = comm.rank == 0
        self.restart = restart
        self.steps: list[dict] = [] if restart is None else list(restart.steps)
        self.displacements: list[np.ndarray] = [] if restart is None else list(restart.displacements)
        self.t0 = time.perf_counter()

    def run(self) -> dict:
        scene = self.scene
        model = build_model(scene, self.comm)
        self.model = model
        solver = make_solver(scene, model)
        self.reference_thickness = model.central_thickness_mm()
        levels, start_iop, increment = scene.loading.levels(), 0.0, None
        if self.restart is not None:
            model.set_displacement_from_grid(self.restart.displacements[-1])
            levels = levels[len(self.restart.steps):]
            start_iop, increment = self.restart.iop_mmHg, self.restart.increment
            model.set_iop_mmHg(start_iop)
        if self.rank0:
            self.outdir.mkdir(parents=True, exist_ok=True)
            if self.restart is None:
                clear_previous_results(self.outdir)
            out.atomic_write_text(self.outdir / "scene.toml", scene_to_toml(scene))
        self.comm.barrier()
        self.fields = FieldWriter(model, self.outdir, scene.output.fields)
        progress = Progress(len(levels), self.rank0 and not self.quiet)
        unit = "Newton it." if scene.solver.method == "newton" else "DR it."
        flag = InterruptFlag(self.comm)
        failure = interrupted = None

        def on_level(rec):
            self._record(rec)
            progress.update(rec, unit)
            flag.check(len(self.steps))

        try:
            ramp(levels, model.set_iop_mmHg, solver, start_iop=start_iop, start_increment=increment,
                 max_cutbacks=scene.solver.max_cutbacks, max_substeps=scene.solver.max_substeps,
                 on_level=on_level)
        except LoadSteppingFailure as err:
            failure = err
        except Interrupted as err:
            interrupted = err
        finally:
            progress.close()
            flag.restore()
        self.fields.close()
        summary = self._finish(failure, interrupted is not None)
        if failure is not None:
            raise SolverFailure(str(failure) + f"; results of the converged steps are in {self.outdir}"
                                f" (resume with --restart {self.outdir})")
        if interrupted is not None:
            raise interrupted
        return summary

    def _record(self, rec: LevelRecord) -> None:
        model = self.model
        step = {"iop_mmHg": rec.iop_mmHg, "apex_displacement_mm": model.apex_displacement_mm(),
                "central_thickness_mm": model.central_thickness_mm(),
                "reference_central_thickness_mm": self.reference_thickness,
                "iterations": rec.iterations, "substeps": rec.substeps, "cutbacks": rec.cutbacks,
                "residual_norms": rec.residual_norms, "wall_s": rec.wall_s}
        if rec.extra and any(rec.extra):
            step["solver"] = rec.extra
        self.steps.append(step)
        disp = model.gather_displacement()
        self.fields.write(rec.iop_mmHg, disp)
        if self.rank0:
            self.displacements.append(disp)
            self._write_tables(status="running")
            write_restart(self.outdir / "restart.npz", self.scene, self.steps, self.displacements,
                          rec.iop_mmHg, rec.next_increment)

    def _write_tables(self, status: str, failure: str | None = None) -> dict:
        scene, model = self.scene, self.model
        report = mesh_report(model.cmesh.grid, scene.geometry)
        report["symmetry_requested"] = scene.mesh.symmetry
        choice = scene.resolution_choice
        report["resolution"] = choice.report() if choice else {"requested": "manual"}
        imap = model.V.dofmap.index_map  # (q2 has edge, face and cell nodes too)
        report["dofs"] = int(imap.size_global * model.V.dofmap.index_map_bs)
        summary = {"schema": SUMMARY_SCHEMA, "status": status, "failure": failure,
                   "scene": scene.to_dict(), "versions": versions(),
                   "mpi_ranks": self.comm.size, "mesh": report,
                   "trusses": model.trusswork.counts if model.trusses is not None else
                   {"total": 0, "collagen": 0, "crosslink": 0},
                   "steps": self.steps, "wall_s": time.perf_counter() - self.t0}
        if scene.topography.active:
            summary["geometry_fit"] = scene.topography.report()
        out.write_json(self.outdir / "summary.json", summary)
        out.write_curve_csv(self.outdir / "curve.csv", self.steps)
        iop = np.array([s["iop_mmHg"] for s in self.steps])
        disp = np.array(self.displacements) if self.displacements else np.zeros((0, len(model.cmesh.grid.nodes), 3))
        out.write_npz(self.outdir / "solution.npz", iop_mmHg=iop, displacement=disp)
        return summary

    def _finish(self, failure, interrupted=False) -> dict | None:
        if not self.rank0:
            return None
        status = "interrupted" if interrupted else ("completed" if failure is None else "failed")
        summary = self._write_tables(status, None if failure is None else str(failure))
        if self.scene.output.plots and self.steps:
            out.plot_iop_apex(self.outdir / "iop_apex.png", self.steps,
                              f"{self.scene.model.kind}, N_M={self.model.cmesh.grid.params.n_meridian}, "
                              f"N_L={self.model.cmesh.grid.params.n_layers}")
            out.plot_si_profile(self.outdir / "si_profile.png", self.model.cmesh.grid,
                                self.displacements[-1], self.steps[-1]["iop_mmHg"])
        if self.scene.output.clinical and self.steps:
            from .clinical import clinical_report

            try:
                summary["clinical"] = clinical_report(self.model.cmesh.grid, self.displacements[-1],
                                                      self.scene.damage.active,
                                                      self.outdir if self.scene.output.plots else None)
            except (ValueError, np.linalg.LinAlgError) as err:  # a mesh too coarse to fit, say
                summary["clinical"] = {"error": f"{type(err).__name__}: {err}"}
            out.write_json(self.outdir / "summary.json", summary)
        return summary


class FieldWriter:
    """ParaView fields, written into a temporary folder and moved to DIR/fields at the end."""

    def __init__(self, model: CorneaModel, outdir: Path, enabled: bool):
        self.model, self.enabled = model, enabled
        self.final = outdir / "fields"
        self.tmp = outdir / ".fields.tmp"
        self.entries = []
        self.vtx = None
        self.last_displacement = None
        if not enabled:
            return
        comm = model.cmesh.comm
        if comm.rank == 0:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp.mkdir(parents=True)
        comm.barrier()
        import dolfinx.io
        self.vtx = dolfinx.io.VTXWriter(comm, self.tmp / "displacement.bp",
                                        [model.u, model.damage_function()], engine="BP4")

    def write(self, iop_mmHg: float, displacement) -> None:
        if not self.enabled:
            return
        self.last_displacement = displacement
        self.vtx.write(iop_mmHg)
        state = self.model.gather_truss_state()
        if state is None or displacement is None:
            return
        tw = self.model.trusswork
        name = f"trusses_{len(self.entries):03d}.vtu"
        text = out.truss_vtu(self.model.cmesh.grid.nodes, displacement, tw.nodes, tw.kind, *state)
        out.atomic_write_text(self.tmp / name, text)
        self.entries.append((iop_mmHg, name))

    def close(self) -> None:
        if not self.enabled:
            return
        self.vtx.close()
        comm = self.model.cmesh.comm
        if comm.rank == 0:
            if self.entries:
                out.atomic_write_text(self.tmp / "trusses.pvd", out.pvd(self.entries))
            if self.last_displacement is not None:
                from .clinical import write_anterior_surface
                write_anterior_surface(self.tmp / "anterior_surface.vtu", self.model.cmesh.grid,
                                       self.last_displacement)
            shutil.rmtree(self.final, ignore_errors=True)
            self.tmp.rename(self.final)
        comm.barrier()


@dataclass
class RestartState:
    """What `cornea run --restart DIR` resumes from (DIR/restart.npz)."""

    scene_toml: str
    steps: list
    displacements: list
    iop_mmHg: float
    increment: float


def write_restart(path: Path, scene: Scene, steps, displacements, iop_mmHg, increment) -> None:
    import json

    out.write_npz(path, scene_toml=np.array(scene_to_toml(scene)), steps_json=np.array(json.dumps(steps)),
                  displacements=np.array(displacements), iop_mmHg=np.array(iop_mmHg),
                  increment=np.array(increment))


def read_restart(directory: Path, scene: Scene) -> RestartState:
    """Load DIR/restart.npz, checking it was written by the same scene."""
    import json

    from .errors import InputError

    path = Path(directory) / "restart.npz"
    try:
        data = np.load(path)
        state = RestartState(str(data["scene_toml"]), json.loads(str(data["steps_json"])),
                             list(data["displacements"]), float(data["iop_mmHg"]), float(data["increment"]))
    except (OSError, KeyError, ValueError) as err:
        raise InputError("--restart", f"no usable restart file {path} ({err})") from None
    if state.scene_toml != scene_to_toml(scene):
        raise InputError("--restart", f"{path} was written by a different scene (compare {Path(directory) / 'scene.toml'})")
    if scene.model.element == "q2":
        raise InputError("--restart", "needs element 'q1' or 'q1-sri' (the restart file holds vertex values)")
    if len(state.steps) >= len(scene.loading.levels()):
        raise InputError("--restart", f"{path}: every level was already solved")
    return state
