"""IOP load stepping with adaptive cut-back, shared by Newton and dynamic relaxation.

Each user level (an output step) is approached from the last converged IOP by sub-increments:
a failed increment is halved (at most `max_cutbacks` times in a row) and retried from the last
converged state; an increment that converged easily grows by `growth` for the next sub-step.
What "easily" means is the solver's: a solver with an `easy_iterations` attribute sets it
(None: every converged sub-step; dynamic relaxation), else `ramp`'s argument (Newton's 4).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

from petsc4py import PETSc


@dataclass
class StepResult:
    """What one solve at a fixed load reports."""

    converged: bool
    iterations: int
    reason: str
    residual_norms: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)


class StepSolver(Protocol):
    """solve_step() at the model's current load; optionally `easy_iterations` (module docstring)."""

    def solve_step(self) -> StepResult: ...


@dataclass
class LevelRecord:
    """One user level reached: the IOP, the sub-steps it took and their cost."""

    iop_mmHg: float
    substeps: int
    iterations: int
    cutbacks: int
    residual_norms: list
    wall_s: float
    extra: list
    next_increment: float = 0.0  # the sub-step size the next level starts from (mmHg)
    path: dict | None = None  # a path-following point's own data (workflows/path.py)


class LoadSteppingFailure(Exception):
    def __init__(self, iop_target, iop_reached, result: StepResult):
        self.iop_target, self.iop_reached, self.result = iop_target, iop_reached, result
        super().__init__(f"no convergence towards IOP {iop_target:g} mmHg after cut-backs "
                         f"(last converged {iop_reached:g} mmHg; solver reason: {result.reason})")


def ramp(levels, set_iop: Callable[[float], None], solver: StepSolver, max_cutbacks: int = 8,
         on_level: Callable[[LevelRecord], None] | None = None, start_iop: float = 0.0,
         easy_iterations: int = 4, growth: float = 1.5, max_substeps: int = 64,
         start_increment: float | None = None) -> list[LevelRecord]:
    """Solve through the IOP levels. Raises LoadSteppingFailure, the state left at the last
    converged sub-step (the solver restores it on failure). A level needing more than
    `max_substeps` solves (converged or not) fails too: the model is creeping, not converging."""
    records = []
    easy_iterations = getattr(solver, "easy_iterations", easy_iterations)
    current = start_iop
    increment = start_increment  # a restart passes the increment the interrupted run had reached
    for target in levels:
        t0 = time.perf_counter()
        increment = target - current if increment is None else min(increment, target - current)
        cutbacks = substeps = iterations = cutbacks_in_row = 0
        norms, extra = [], []
        while current < target - 1e-12:
            trial = min(current + increment, target)
            set_iop(trial)
            result = solver.solve_step()
            if substeps + cutbacks >= max_substeps:
                set_iop(current)
                raise LoadSteppingFailure(target, current, StepResult(
                    False, result.iterations, f"more than {max_substeps} sub-steps for one level"))
            if result.converged:
                current = trial
                substeps += 1
                iterations += result.iterations
                norms.extend(result.residual_norms)
                extra.append(result.extra)
                cutbacks_in_row = 0
                if easy_iterations is None or result.iterations <= easy_iterations:
                    increment *= growth
                continue
            cutbacks += 1
            cutbacks_in_row += 1
            if cutbacks_in_row > max_cutbacks:
                set_iop(current)
                raise LoadSteppingFailure(target, current, result)
            increment *= 0.5
        record = LevelRecord(target, substeps, iterations, cutbacks, norms,
                             time.perf_counter() - t0, extra, increment)
        records.append(record)
        if on_level is not None:
            on_level(record)
    return records


class LinearPredictor:
    """Initial guess of a load step by linear extrapolation along the load path:

        u_{n+1}^0 = u_n + (p_{n+1} − p_n)/(p_n − p_{n−1}) (u_n − u_{n−1}),

    p the model's IOP, (p_n, u_n), (p_{n−1}, u_{n−1}) the last two converged states. The first
    step starts from u_n itself, and the unloaded reference state u = 0 counts as the converged
    state at p = 0. Both the Newton and the dynamic-relaxation adapter use it: it moves the start
    of a step closer to the solution without changing what the step converges to. For DR, whose
    iterations grow with log(‖R⁰‖/tolerance) and are spent on the slow, smooth modes the load
    increment excites, this removes a large part of each step's work.

    The history is trusted only while the state a step starts from is bit-for-bit the last
    converged one (u_n); anything else (a state set by the caller) resets it. Failures need no
    bookkeeping: the adapters restore u_n, and the retried (cut-back) step extrapolates again.
    """

    def __init__(self, model, enabled: bool = True):
        self.model, self.enabled = model, enabled
        self._states: list = []  # [(p, Vec)], at most two, oldest first
        self._work = None

    def _pressure(self) -> float:
        return self.model.load_parameter

    def predict(self, x) -> bool:
        """x holds the state the step starts from (u_n); overwrite it with the prediction.
        Returns whether an extrapolation was applied."""
        if not self.enabled:
            return False
        if self._states:
            diff = self._work if self._work is not None else x.duplicate()
            self._work = diff
            diff.waxpy(-1.0, self._states[-1][1], x)
            if diff.norm(PETSc.NormType.INFINITY) != 0.0:  # not the last converged state
                self._clear()
        if not self._states:
            if x.norm(PETSc.NormType.INFINITY) != 0.0:
                return False  # an unknown start state: nothing to extrapolate from
            self._states.append((0.0, x.copy()))
        if len(self._states) < 2:
            return False
        (p0, u0), (p1, u1) = self._states
        if p1 == p0:
            return False
        ratio = (self._pressure() - p1) / (p1 - p0)
        x.axpy(ratio, u1)
        x.axpy(-ratio, u0)  # x = u1 + ratio (u1 − u0)
        return True

    def accept(self, x) -> None:
        """Record x as the converged state at the model's current IOP."""
        if not self.enabled:
            return
        if len(self._states) == 2:
            old = self._states.pop(0)[1]
            x.copy(old)
        else:
            old = x.copy()
        self._states.append((self._pressure(), old))

    def close(self) -> None:
        """Destroy the stored states and the work vector."""
        self._clear()
        if self._work is not None:
            self._work.destroy()
            self._work = None

    def _clear(self) -> None:
        for _, vec in self._states:
            vec.destroy()
        self._states = []
