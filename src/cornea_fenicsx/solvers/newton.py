"""Newton's method via PETSc SNES (newtonls + line search) on a model of `protocol.Model`.

The options are `newton_options.NewtonOptions`; each solver puts them under its own prefix, in
the global database only while its SNES reads them (`petsc_options.py`). The direct solver's
factorisation follows the model's `tangent_is_symmetric` (LDLᵀ or LU; `newton_options.py`).
Near the solution a step reuses its last Jacobian (`NewtonOptions.jacobian_reuse`, `_jacobian`).
`close()` destroys the SNES, the Jacobian and the vectors.
"""

from __future__ import annotations

import math

import numpy as np
from petsc4py import PETSc

from . import petsc_options
from .newton_options import NewtonOptions
from .stepping import LinearPredictor, StepResult

SNES_REASONS = {getattr(PETSc.SNES.ConvergedReason, name): name
                for name in dir(PETSc.SNES.ConvergedReason) if not name.startswith("_")}


def snes_reason_name(reason: int) -> str:
    return SNES_REASONS.get(reason, str(reason))


class NewtonSolver:
    """One SNES bound to a model; `solve_step` solves R(u) = 0 at the model's current load."""

    def __init__(self, model, options: NewtonOptions = NewtonOptions(), predictor: bool = True):
        """predictor: start each step from the linear extrapolation of the last two converged
        states (`stepping.LinearPredictor`) instead of the last one.
        InputError (before anything is allocated) for linear_solver 'ldlt' on a model whose
        tangent is not symmetric."""
        self._petsc_options = options.to_petsc(bool(model.tangent_is_symmetric))
        self.model, self.options = model, options
        self.predictor = LinearPredictor(model, predictor)
        self.J = model.create_matrix()
        self.b = model.create_vector()
        self.x = model.create_vector()
        self.last_converged = model.create_vector()
        self.nullspace = self._nullspace_storage = None
        snes = PETSc.SNES().create(model.comm)
        self.prefix = petsc_options.unique_prefix("newton")
        snes.setOptionsPrefix(self.prefix)
        snes.setFunction(lambda s, x, b: model.residual(x, b), self.b)
        snes.setJacobian(self._jacobian, self.J, self.J)
        with petsc_options.scoped(self.prefix, self._petsc_options):
            snes.setFromOptions()
            snes.getKSP().setFromOptions()
        snes.setConvergenceTest(self._converged)
        snes.setConvergenceHistory(length=options.max_iterations + 1, reset=True)
        if options.linear_solver == "gmres-gamg":
            self.nullspace, self._nullspace_storage = model.rigid_body_modes()
            self.J.setNearNullSpace(self.nullspace)
        self.snes = snes
        self._history, self._why = [], ""
        self._jacobians = 0  # Jacobians evaluated in the current step

    def _jacobian(self, snes, x, J, P):
        """J = dR/du at x, unless the last iteration cut ||R|| by the factor `jacobian_reuse` or
        more: then J stays as it is, and PETSc keeps the factorisation (or GAMG hierarchy) of an
        unchanged operator. That iteration is a chord step: near the solution it contracts ||R||
        about as much as the last Newton step did, for a residual and a back-substitution instead
        of an assembly and a factorisation. A weaker contraction brings a new J at the next
        iteration; every step starts with one (its first iteration has no history)."""
        h = self._history  # ||R|| of this step's iterates so far, the current one last
        if len(h) >= 2 and h[-1] <= self.options.jacobian_reuse * h[-2]:
            return
        self.model.jacobian(x, J)
        self._jacobians += 1

    def _converged(self, snes, it, norms):
        """PETSc's norm test plus a stagnation test, so a hopeless step fails fast (and the
        load stepping cuts back) instead of creeping along with tiny line-search steps."""
        R = PETSc.SNES.ConvergedReason
        fnorm = norms[2]
        if it == 0:
            self._history = []
        self._history.append(fnorm)
        o = self.options
        if not math.isfinite(fnorm):
            self._why = "residual norm is not finite"
            return R.DIVERGED_FNORM_NAN
        if fnorm <= o.atol:
            return R.CONVERGED_FNORM_ABS
        if fnorm <= o.rtol * self._history[0]:
            return R.CONVERGED_FNORM_RELATIVE
        if it >= o.max_iterations:
            return R.DIVERGED_MAX_IT
        w = o.stagnation_window
        if it >= w and fnorm > 0.9 * self._history[it - w]:
            self._why = f"stagnated: ||R|| fell by less than 10 % in {w} iterations"
            return R.DIVERGED_DTOL
        return R.ITERATING

    def solve_step(self) -> StepResult:
        """Newton from the model's current u. On failure u keeps its value at entry."""
        self._why, self._jacobians = "", 0
        u = self.model.state
        u.copy(self.x)
        u.copy(self.last_converged)
        self.predictor.predict(self.x)
        try:
            with petsc_options.scoped(self.prefix, self._petsc_options):
                self.snes.solve(None, self.x)
        except Exception as err:  # a PETSc error inside the callbacks (e.g. a NaN) counts as divergence
            return self._failed(f"PETSc error: {str(err).splitlines()[0]}")
        reason = self.snes.getConvergedReason()
        history = [float(r) for r in self.snes.getConvergenceHistory()[0]]
        if reason > 0 and all(np.isfinite(history)):
            self.model.set_state(self.x)
            self.predictor.accept(self.x)
            return StepResult(True, self.snes.getIterationNumber(), snes_reason_name(reason), history,
                              self._linear_report())
        why = snes_reason_name(reason)
        if reason == PETSc.SNES.ConvergedReason.DIVERGED_DTOL and self._why:
            why = f"{why} ({self._why})"
        return self._failed(why, history)

    def _linear_report(self) -> dict:
        """What this step's linear algebra cost (summary.json steps[].solver): the Jacobians
        evaluated (each with its factorisation or preconditioner set-up), and an iterative
        solver's Krylov iterations, summed over its Newton iterations."""
        report = {"jacobians": self._jacobians}
        if self.options.linear_solver == "gmres-gamg":
            report["linear_iterations"] = int(self.snes.getLinearSolveIterations())
        return report

    def _failed(self, reason, history=()):
        # the callbacks overwrote model.u with trial states: restore the last converged one
        self.model.set_state(self.last_converged)
        return StepResult(False, self.snes.getIterationNumber(), reason, list(history))

    def close(self) -> None:
        """Destroy the SNES (with its KSP and PC), the Jacobian, the vectors and the nullspace."""
        self.predictor.close()
        for obj in (self.snes, self.J, self.b, self.x, self.last_converged, self.nullspace):
            if obj is not None:
                obj.destroy()
        self.snes = self.J = self.b = self.x = self.last_converged = self.nullspace = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
