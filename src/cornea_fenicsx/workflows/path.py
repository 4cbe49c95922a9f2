"""`solver.method = "arc-length"`: the run follows the equilibrium path by arc length
(`solvers.arc_length`) from the unloaded cornea (or a restart) towards the last IOP level,
through limit points, instead of ramping the IOP through the levels.

Every converged point of the path is recorded like a level (summary.json `steps`, the fields,
solution.npz), with its `load_factor` (IOP / target), `stable` (no negative pivot of the LDLᵀ
tangent; null where the tangent is not symmetric), `negative_pivots` and `limit_point`. The
path ends on the target IOP, at `max_displacement` (the apex displacement, mm), after
`max_steps` points, or when a step fails. When it found a limit load (an IOP maximum) short of
the target the run has its answer: status "limit-load", exit 0 (docs/outputs.md).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from ..errors import SolverFailure
from ..fem.parameters import MMHG_TO_MPA
from ..solvers.stepping import LevelRecord


class PathFailure(SolverFailure):
    """The path could not be followed further and found no limit load short of the target."""


def arc_length_solver(scene, model):
    """The scene's ArcLengthSolver on `model`: the target is the last IOP level, the metric the
    apex displacement (mm). The caller closes it."""
    from ..solvers.arc_length import ArcLengthSolver

    target = scene.loading.levels()[-1] * MMHG_TO_MPA
    options = dataclasses.replace(scene.solver.arc_length, target_load=target)
    return ArcLengthSolver(model, options, metric=lambda x: model.apex_displacement_mm())


def limit_point_report(point) -> dict:
    """A limit point as summary.json lists it (IOP in mmHg)."""
    return {"iop_mmHg": point.load_parameter / MMHG_TO_MPA, "apex_displacement_mm": point.metric,
            "step": point.step, "kind": point.kind, "iop_error_mmHg": point.load_error / MMHG_TO_MPA,
            "refined": point.refined}


def bifurcation_report(point) -> dict:
    """A bifurcation point as summary.json lists it (IOP in mmHg)."""
    lo, hi = point.load_bracket
    return {"iop_mmHg": point.load_parameter / MMHG_TO_MPA, "iop_bracket_mmHg": [lo / MMHG_TO_MPA, hi / MMHG_TO_MPA],
            "apex_displacement_mm": point.metric, "step": point.step, "negative_pivots": list(point.pivots),
            "refined": point.refined}


def level_record(arc_step, wall_s: float) -> LevelRecord:
    """An ArcStep as the run records a level, its path data in `path`."""
    path = {"load_factor": None, "stable": arc_step.stable, "negative_pivots": arc_step.negative_pivots,
            "limit_point": arc_step.is_limit, "bifurcation": arc_step.bifurcation,
            "arc_length_mmHg": arc_step.arc_length / MMHG_TO_MPA}
    return LevelRecord(arc_step.load_parameter / MMHG_TO_MPA, 1, arc_step.iterations, arc_step.cutbacks,
                       list(arc_step.residual_norms), wall_s, [], arc_step.arc_length, path=path)


class PathRun:
    """Follows the path for a `Job`: `run(on_point)` calls on_point(LevelRecord) after every
    converged point; `limit_points`, `end` (why it ended) and `limit_load` afterwards."""

    def __init__(self, scene, model, solver, restart=None):
        self.scene, self.model, self.solver = scene, model, solver
        self.target_mmHg = scene.loading.levels()[-1]
        self.limit_points: list[dict] = []
        self.bifurcation_points: list[dict] = []
        self.end = ""
        self._start(restart)

    def _start(self, restart) -> None:
        state = None if restart is None else restart.extra
        if not state:
            self.solver.start()
            return
        self.limit_points, self.bifurcation_points = json.loads(str(state["arc_limit_points"]))
        increment = self._vector_from_grid(state["arc_increment"])
        try:
            self.solver.start(increment=increment, load_increment=float(state["arc_load_increment"]),
                              arc_length=float(state["arc_length"]),
                              displacement_scale=float(state["arc_displacement_scale"]),
                              force_scale=float(state["arc_force_scale"]), step=int(state["arc_step"]))
        finally:
            increment.destroy()

    def _vector_from_grid(self, values):
        """A PETSc vector holding grid-ordered vertex values (the model's state is kept)."""
        model = self.model
        saved = model.state.copy()
        model.set_displacement_from_grid(values)
        vec = model.state.copy()
        model.set_state(saved)
        saved.destroy()
        return vec

    def run(self, on_point) -> None:
        import time

        solver = self.solver
        while not solver.finished:
            t0 = time.perf_counter()
            step = solver.advance()
            if not step.converged:
                break
            if step.limit_point is not None:
                self.limit_points.append(limit_point_report(step.limit_point))
            if step.bifurcation_point is not None:
                self.bifurcation_points.append(bifurcation_report(step.bifurcation_point))
            record = level_record(step, time.perf_counter() - t0)
            record.path["load_factor"] = record.iop_mmHg / self.target_mmHg
            on_point(record)
        self.end = solver.reason
        if self.limit_load is None and not self.reached_target and "no convergence" in self.end:
            raise PathFailure(f"the path could not be followed beyond IOP "
                              f"{self.model.load_parameter / MMHG_TO_MPA:g} mmHg ({self.end})")

    @property
    def reached_target(self) -> bool:
        return self.end.startswith("target_load")

    @property
    def limit_load(self) -> dict | None:
        """The first IOP maximum short of the target, if the path did not reach the target."""
        if self.reached_target:
            return None
        maxima = [p for p in self.limit_points if p["kind"] == "maximum" and p["iop_mmHg"] < self.target_mmHg]
        return maxima[0] if maxima else None

    def restart_state(self) -> dict:
        """What restart.npz keeps of the path to go on from its last point."""
        solver = self.solver
        increment = self._grid_values(solver.increment)
        return {"arc_increment": increment, "arc_load_increment": np.array(solver.load_increment),
                "arc_length": np.array(solver.arc_length), "arc_displacement_scale": np.array(solver.displacement_scale),
                "arc_force_scale": np.array(solver.force_scale), "arc_step": np.array(solver.step),
                "arc_limit_points": np.array(json.dumps([self.limit_points, self.bifurcation_points]))}

    def _grid_values(self, vec):
        """vec in grid node order, (n, 3), on rank 0 (collective)."""
        model = self.model
        saved = model.state.copy()
        model.set_state(vec)
        values = model.gather_displacement()
        model.set_state(saved)
        saved.destroy()
        return values
