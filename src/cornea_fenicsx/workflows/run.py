"""`cornea run`: a scene from mesh to results. Output files in DIR (docs/outputs.md):

summary.json, curve.csv, iop_apex.png, si_profile.png, solution.npz, scene.toml (the scene as
run, every key explicit) and fields/ (displacement.bp for ParaView's ADIOS2 reader,
trusses.pvd + trusses_NNN.vtu). After each converged level summary.json, curve.csv and
solution.npz are rewritten, so a failed run keeps the converged steps' results.
"""

from __future__ import annotations

import contextlib
import shutil
import time
from pathlib import Path

import numpy as np

from ..errors import InputError, SolverFailure
from ..results import files as out
from ..results.plot_worker import drawing_processes, start_plotter
from ..results.mirror import mirror_vectors, whole_grid, whole_node_ijs
from ..results.restart import RestartState, load_restart, write_restart
from .console import InterruptFlag, Interrupted, Progress
from .factories import build_model, make_solver, versions
from .figures import RunFigures
from .memory import choose_linear_solver
from .path import PathFailure, PathRun
from .progression import DamageProgression, clinical_snapshot
from .reference import scene_geometry
from .scene import Scene
from .scene_io import scene_to_toml

SUMMARY_SCHEMA = "cornea-fenicsx/summary/1"
RESULT_FILES = ("summary.json", "curve.csv", "iop_apex.png", "si_profile.png", "solution.npz",
                "scene.toml", "restart.npz", "progression.png") + tuple(
    f"{kind}_{label}.png" for kind in ("power_axial", "power_tangential", "pachymetry")
    for label in ("reference", "final"))


def clear_previous_results(outdir: Path) -> None:
    """Remove what an earlier run left in DIR, so a rerun never shows a mix of old and new."""
    for name in RESULT_FILES:
        (outdir / name).unlink(missing_ok=True)
    shutil.rmtree(outdir / "fields", ignore_errors=True)


def read_restart(directory: Path, scene: Scene) -> RestartState:
    """Load DIR/restart.npz, checking it was written by the same scene."""
    state = load_restart(directory)
    path = Path(directory) / "restart.npz"
    if state.scene_toml != scene_to_toml(scene):
        raise InputError("--restart", f"{path} was written by a different scene (compare {Path(directory) / 'scene.toml'})")
    if scene.model.element == "q2":
        raise InputError("--restart", "needs element 'q1' or 'q1-sri' (the restart file holds vertex values)")
    if scene.solver.method != "arc-length" and len(state.steps) >= len(scene.loading.levels()):
        raise InputError("--restart", f"{path}: every level was already solved")
    if scene.solver.method == "arc-length" and not state.extra:
        raise InputError("--restart", f"{path} holds no arc-length path to go on with")
    return state


class Job(RunFigures):
    """One run of a scene into an output directory (optionally resumed from a restart file)."""

    def __init__(self, scene: Scene, outdir: Path, comm, quiet: bool = False, restart=None, plotter=None):
        """plotter: the run's `start_plotter`, if the caller started it earlier (the Job then owns
        it); else the run starts its own."""
        self.scene, self.outdir, self.comm, self.quiet = scene, Path(outdir), comm, quiet
        self.plotter = plotter
        self.rank0 = comm.rank == 0
        self.restart = restart
        self.steps: list[dict] = [] if restart is None else list(restart.steps)
        self.displacements: list[np.ndarray] = [] if restart is None else list(restart.displacements)
        self.t0 = time.perf_counter()
        self._whole = None  # the whole cornea's grid, when a reduced model is mirrored
        self._mesh_info = None
        self._final = None  # (grid, displacement, Pending clinical state or None) shown for the last level
        self._reference = None  # the Pending clinical state of the reference geometry
        self._summary = None  # rank 0: the summary of the final tables (`_close_levels`)
        self.path = None  # the PathRun of an arc-length run
        self.progression = None  # the DamageProgression of a run with damage.progression_steps
        # where the run's wall time goes (summary.json "timings_s"; benchmarks/overhead.py)
        self.timings = {"model_s": 0.0, "solve_s": 0.0, "outputs_s": 0.0}

    @contextlib.contextmanager
    def _timed(self, key: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timings[key] += time.perf_counter() - t0

    def run(self) -> dict:
        # the plot worker starts first (if the caller did not): it imports matplotlib while the
        # model is built
        self.drawing = drawing_processes(self.comm.size)
        if self.plotter is None:
            self.plotter = start_plotter(self.rank0 and self.scene.output.plots, self.comm.size)
        try:
            with self._timed("model_s"):
                self.model = model = build_model(self.scene, self.comm)
            self.linear_solver = choose_linear_solver(self.scene, self.comm)
            try:
                solver = make_solver(self.scene, model, linear_solver=self.linear_solver.linear_solver)
                try:
                    failure, interrupted = self._solve(model, solver)
                finally:
                    solver.close()
            finally:
                model.close()
            summary = self._finish()
        except BaseException:
            if self.plotter is not None:
                self.plotter.abort()
            raise
        if failure is not None:
            raise SolverFailure(str(failure) + f"; results of the converged steps are in {self.outdir}"
                                f" (resume with --restart {self.outdir})")
        if interrupted is not None:
            raise interrupted
        return summary

    def _start(self, model):
        """The levels still to solve, the IOP they start from and the first sub-step size."""
        self.reference_thickness = model.central_thickness_mm()
        levels, start_iop, increment = self.scene.loading.levels(), 0.0, None
        if self.restart is not None:
            model.set_displacement_from_grid(self.restart.displacements[-1])
            levels = levels[len(self.restart.steps):]
            start_iop, increment = self.restart.iop_mmHg, self.restart.increment
            model.set_iop_mmHg(start_iop)
        if self.rank0:
            self.outdir.mkdir(parents=True, exist_ok=True)
            if self.restart is None:
                clear_previous_results(self.outdir)
            out.atomic_write_text(self.outdir / "scene.toml", scene_to_toml(self.scene))
        self.comm.barrier()
        return levels, start_iop, increment

    def _solve(self, model, solver):
        """Ramp through the levels or follow the path; (the failure or None, the interrupt or
        None)."""
        from ..results.fields import FieldWriter
        from ..solvers.stepping import LoadSteppingFailure

        scene = self.scene
        levels, start_iop, increment = self._start(model)
        with self._timed("outputs_s"):
            whole = (scene_geometry(scene), self._whole_grid()) if self.mirrored else None
            if self.rank0 and scene.output.clinical:  # needs no solve: computed and drawn during it
                self._reference = self._clinical_state(None, "reference")
            if self.plotter is not None:
                self._prepare_lines([("prepare_si_profile", (self._shown_grid(),), 1.0)])
                self.plotter.warm_up()  # the layouts the reference maps did not draw
            # (the truss files in the worker, in order: its partner, which draws the line plots,
            # stays free to render their backgrounds)
            self.fields = FieldWriter(model, self.outdir, scene.output.fields, whole, beside=self._submitter(False))
        method = scene.solver.method
        progress = Progress(None if method == "arc-length" else len(levels), self.rank0 and not self.quiet)
        unit = {"newton": "Newton it.", "dynamic-relaxation": "DR it.", "arc-length": "corrector it."}[method]
        flag = InterruptFlag(self.comm)
        failure = interrupted = None

        def on_level(rec):
            self._record(rec)
            progress.update(rec, unit)
            flag.check(len(self.steps))

        outputs_before, t0 = self.timings["outputs_s"], time.perf_counter()
        try:
            self._follow(model, solver, levels, start_iop, increment, on_level)
        except (LoadSteppingFailure, PathFailure) as err:
            failure = err
        except Interrupted as err:
            interrupted = err
        finally:
            progress.close()
            flag.restore()
            # the levels' outputs are timed inside the ramp (on_level): the rest is the solve
            self.timings["solve_s"] += time.perf_counter() - t0 - (self.timings["outputs_s"] - outputs_before)
        with self._timed("outputs_s"):
            self._close_levels(failure, interrupted is not None)
        return failure, interrupted

    def _close_levels(self, failure, interrupted: bool) -> None:
        """After the last level: its figures submitted if the run stopped before it, the final
        tables written (rank 0) while the plot worker computes its clinical state, then the
        fields closed, their anterior surface showing that state."""
        if self.rank0:
            if self.steps and self._final is None:  # the run stopped before its last level
                self._submit_final_figures()
            self._summary = self._write_final_tables(failure, interrupted)
        self.fields.close(self._final_anterior_state())

    def _final_anterior_state(self):
        """The last level's anterior state if it was analysed on the grid the fields show (rank 0;
        the fields' anterior surface reuses it), else None."""
        if self._final is None:
            return None
        grid, _, state = self._final
        state = state.result() if state is not None else None
        return state if isinstance(state, tuple) and grid is self.fields.grid else None

    def _follow(self, model, solver, levels, start_iop, increment, on_level) -> None:
        """Through the levels by load stepping, or along the path by arc length."""
        from ..solvers.stepping import ramp

        scene, opts = self.scene, self.scene.solver
        if opts.method == "arc-length":
            self.path = PathRun(scene, model, solver, self.restart)
            self.path.run(on_level)
            return
        progression = self.progression = DamageProgression(scene, model) if scene.damage.progression_steps else None
        if progression is not None:
            progression.start(self.steps)
        if levels:
            ramp(levels, model.set_iop_mmHg, solver, start_iop=start_iop, start_increment=increment,
                 max_cutbacks=opts.max_cutbacks, max_substeps=opts.max_substeps, on_level=on_level)
            increment = None
        if progression is not None:
            progression.run(solver, on_level, opts.max_cutbacks, opts.max_substeps, start_increment=increment)

    def _record(self, rec) -> None:
        model = self.model
        step = {"iop_mmHg": rec.iop_mmHg, "apex_displacement_mm": model.apex_displacement_mm(),
                "central_thickness_mm": model.central_thickness_mm(),
                "reference_central_thickness_mm": self.reference_thickness,
                "iterations": rec.iterations, "substeps": rec.substeps, "cutbacks": rec.cutbacks,
                "residual_norms": rec.residual_norms, "wall_s": rec.wall_s}
        if rec.extra and any(rec.extra):
            step["solver"] = rec.extra
        if rec.path is not None:
            step.update(rec.path)
        self.steps.append(step)
        with self._timed("outputs_s"):
            self._write_level(rec)

    def _write_level(self, rec) -> None:
        disp = self.model.gather_displacement()
        if self.rank0:
            self.displacements.append(disp)
            if "d_max" in self.steps[-1] and self.scene.output.clinical:
                grid, shown = self._shown(disp)
                self.steps[-1]["clinical"] = clinical_snapshot(grid, shown, self._reference_state, True)
            if self.path is None and len(self.steps) == self._n_levels:
                self._submit_final_figures()  # before the fields: the run waits for them at its end
            elif self.path is None and self.progression is None and len(self.steps) == self._n_levels - 1:
                self._prepare_iop_apex()
        self.fields.write(rec.iop_mmHg, disp)
        path_state = self.path.restart_state() if self.path is not None else {}  # (collective)
        if self.rank0:
            self._write_tables(status="running")
            write_restart(self.outdir / "restart.npz", scene_to_toml(self.scene), self.steps,
                          self.displacements, rec.iop_mmHg, rec.next_increment, **path_state)

    def _mesh_report(self) -> dict:
        from ..fem.mesh import mesh_report

        scene, model = self.scene, self.model
        if self._mesh_info is not None:  # every level rewrites the summary
            return self._mesh_info
        report = mesh_report(model.cmesh.grid, scene.geometry)
        report["symmetry_requested"] = scene.mesh.symmetry
        choice = scene.resolution_choice
        report["resolution"] = choice.report() if choice else {"requested": "manual"}
        imap = model.V.dofmap.index_map  # (q2 has edge, face and cell nodes too)
        report["dofs"] = int(imap.size_global * model.V.dofmap.index_map_bs)
        self._mesh_info = report
        return report

    @property
    def _n_levels(self) -> int:
        """The steps a run records when it ends normally (a path's are not known in advance)."""
        return len(self.scene.loading.levels()) + self.scene.damage.progression_steps

    @property
    def mirrored(self) -> bool:
        """Whether what the user sees is reflected from a reduced model onto the whole cornea."""
        return self.scene.output.mirror and self.model.cmesh.grid.params.symmetry != "full"

    def _shown(self, displacements):
        """(grid, displacements) as shown: the whole cornea when mirrored, else the part solved."""
        part = self.model.cmesh.grid
        if not self.mirrored:
            return part, displacements
        return self._whole_grid(), mirror_vectors(part, displacements)

    def _shown_grid(self):
        """The grid the figures show: the whole cornea's when mirrored, else the part solved."""
        return self._whole_grid() if self.mirrored else self.model.cmesh.grid

    def _whole_grid(self):
        if self._whole is None:  # built once: every level rewrites the tables
            self._whole = whole_grid(scene_geometry(self.scene), self.model.cmesh.grid)
        return self._whole

    def _write_tables(self, status: str, failure: str | None = None, final: bool = False) -> dict:
        """summary.json, curve.csv and solution.npz (compressed when final: rewritten at every
        level until then)."""
        scene, model = self.scene, self.model
        summary = {"schema": SUMMARY_SCHEMA, "status": status, "failure": failure,
                   "scene": scene.to_dict(), "versions": versions(),
                   "mpi_ranks": self.comm.size, "mesh": self._mesh_report(),
                   "solved_part": model.cmesh.grid.params.symmetry, "mirrored": self.mirrored,
                   "trusses": model.trusswork.counts if model.trusses is not None else
                   {"total": 0, "collagen": 0, "crosslink": 0},
                   "steps": self.steps, "wall_s": time.perf_counter() - self.t0}
        if scene.topography.active:
            summary["geometry_fit"] = scene.topography.report()
        if scene.solver.method == "newton":
            summary["linear_solver"] = {"chosen": self.linear_solver.linear_solver, "why": self.linear_solver.why}
        if self.progression is not None:
            summary["damage_progression"] = self.progression.report()
        if self.path is not None:
            summary["path"] = {"end": self.path.end, "target_iop_mmHg": self.path.target_mmHg,
                               "limit_load": self.path.limit_load, "limit_points": self.path.limit_points,
                               "bifurcation_points": self.path.bifurcation_points}
        out.write_json(self.outdir / "summary.json", summary)
        out.write_curve_csv(self.outdir / "curve.csv", self.steps)
        iop = np.array([s["iop_mmHg"] for s in self.steps])
        part = model.cmesh.grid
        disp = np.array(self.displacements) if self.displacements else np.zeros((0, len(part.nodes), 3))
        ijs = part.node_ijs
        if self.mirrored:  # (the whole grid is not built for it: its hexahedra are 70 MB at 1M dofs)
            ijs, disp = whole_node_ijs(part), mirror_vectors(part, disp)
        out.write_npz(self.outdir / "solution.npz", compress=final, iop_mmHg=iop, displacement=disp,
                      node_grid_index=ijs, solved_part=np.array(part.params.symmetry))
        return summary

    def _finish(self) -> dict | None:
        if not self.rank0:
            return None
        with self._timed("outputs_s"):
            summary = self._write_results()
        summary["timings_s"] = {**self.timings, "total_s": time.perf_counter() - self.t0}
        out.write_json(self.outdir / "summary.json", summary)
        return summary

    def _write_final_tables(self, failure, interrupted: bool) -> dict:
        """The tables of the converged levels, with the run's status; the summary."""
        status = "interrupted" if interrupted else ("completed" if failure is None else "failed")
        if status == "completed" and self.path is not None and self.path.limit_load is not None:
            status = "limit-load"  # the target lies beyond the limit load: the run's answer
        if status == "completed" and self.progression is not None and self.progression.critical is not None:
            status = "critical-damage"  # equilibrium lost as the damage grew: the run's answer
        return self._write_tables(status, None if failure is None else str(failure), final=True)

    def _write_results(self) -> dict:
        """The summary with the clinical report, once the figures of the converged levels are
        written."""
        summary = self._summary
        if self.steps:
            grid, final, final_state = self._final
            if final_state is not None:
                summary["clinical"] = self._clinical(grid, final, final_state.result())
        if self.plotter is not None:
            self.plotter.close()  # every figure is written when the run returns
        return summary

    @property
    def _reference_state(self):
        return None if self._reference is None else self._reference.result()

    def _clinical(self, grid, displacement, final_state) -> dict:
        from ..analysis.clinical import clinical_report

        states = {"reference": self._reference_state, "final": final_state}
        errors = [s for s in states.values() if isinstance(s, str)]
        if errors:
            return {"error": errors[0]}
        return clinical_report(grid, displacement, self.scene.damage.active, states)
