"""Newton's method via PETSc SNES (newtonls + line search) on the cornea model.

Linear solvers: 'lu' (MUMPS, default: the tangent is indefinite-prone, so no Cholesky/CG) or
'gmres-gamg' (GMRES + GAMG with the rigid-body near-nullspace, for large meshes). Any PETSc
option can be added under the prefix `cornea_` (scene `solver.petsc_options`, or `--set`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .stepping import LinearPredictor, StepResult

LINEAR_SOLVERS = ("lu", "gmres-gamg")
LINE_SEARCHES = ("bt", "basic", "l2", "cp")
OPTIONS_PREFIX = "cornea_"


@dataclass(frozen=True)
class NewtonOptions:
    """SNES settings. Converged when ||R||_2 <= max(atol, rtol ||R_0||_2) (R_0 at the step's start).

    jacobian_lag: rebuild the Jacobian (and its LU) every this many iterations of a step
    (PETSc -snes_lag_jacobian; every step starts with a fresh one). 1 is Newton's method;
    2 trades quadratic convergence for fewer factorisations: on the healthy demo 44 instead of
    35 iterations but 25 % less time (docs/performance.md)."""

    rtol: float = 1e-10
    atol: float = 1e-12                # N
    max_iterations: int = 25
    stagnation_window: int = 6         # diverged if ||R|| fell by < 10 % over this many iterations
    jacobian_lag: int = 1
    linear_solver: str = "lu"
    line_search: str = "bt"
    petsc_options: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or not 0 <= v < 1:
                raise InputError(name, f"must be a number in [0, 1) (got {v!r})")
        for name in ("max_iterations", "stagnation_window", "jacobian_lag"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise InputError(name, f"must be an integer >= 1 (got {v!r})")
        if self.linear_solver not in LINEAR_SOLVERS:
            raise InputError("linear_solver", f"must be one of {', '.join(LINEAR_SOLVERS)} (got {self.linear_solver!r})")
        if self.line_search not in LINE_SEARCHES:
            raise InputError("line_search", f"must be one of {', '.join(LINE_SEARCHES)} (got {self.line_search!r})")
        if not isinstance(self.petsc_options, dict):
            raise InputError("petsc_options", "must be a table of PETSc option = value")

    def to_petsc(self) -> dict:
        opts = {"snes_type": "newtonls", "snes_linesearch_type": self.line_search,
                "snes_rtol": self.rtol, "snes_atol": self.atol, "snes_stol": 0.0,
                "snes_max_it": self.max_iterations, "snes_divergence_tolerance": -1,
                "snes_lag_jacobian": self.jacobian_lag}
        if self.linear_solver == "lu":
            opts.update({"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"})
        else:
            opts.update({"ksp_type": "gmres", "ksp_rtol": 1e-10, "ksp_max_it": 3000,
                         "ksp_gmres_restart": 100, "pc_type": "gamg"})
        opts.update({str(k): v for k, v in self.petsc_options.items()})
        return opts


SNES_REASONS = {}


def snes_reason_name(reason: int) -> str:
    from petsc4py import PETSc

    if not SNES_REASONS:
        for name in dir(PETSc.SNES.ConvergedReason):
            if not name.startswith("_"):
                SNES_REASONS[getattr(PETSc.SNES.ConvergedReason, name)] = name
    return SNES_REASONS.get(reason, str(reason))


def rigid_body_modes(V):
    """The six rigid-body modes of V as a PETSc near-nullspace (for GAMG), and the dolfinx
    vectors holding them (keep them alive as long as the nullspace)."""
    from petsc4py import PETSc
    import dolfinx.la

    imap, bs = V.dofmap.index_map, V.dofmap.index_map_bs
    n = imap.size_local
    x = V.tabulate_dof_coordinates()[:n]
    basis = [dolfinx.la.vector(imap, bs) for _ in range(6)]
    arrays = [b.array.reshape(-1, 3)[:n] for b in basis]
    for k in range(3):
        arrays[k][:, k] = 1.0
    arrays[3][:, 0], arrays[3][:, 1] = -x[:, 1], x[:, 0]
    arrays[4][:, 0], arrays[4][:, 2] = x[:, 2], -x[:, 0]
    arrays[5][:, 2], arrays[5][:, 1] = x[:, 1], -x[:, 2]
    dolfinx.la.orthonormalize(basis)
    vecs = [b.petsc_vec for b in basis] if hasattr(basis[0], "petsc_vec") else None
    if vecs is None:
        vecs = [dolfinx.la.petsc.create_petsc_vector_wrap(b) for b in basis]
    return PETSc.NullSpace().create(vectors=vecs, comm=V.mesh.comm), basis


class NewtonSolver:
    """One SNES bound to a model; `solve_step` solves R(u) = 0 at the model's current load."""

    def __init__(self, model, options: NewtonOptions = NewtonOptions(), predictor: bool = True):
        """predictor: start each step from the linear extrapolation of the last two converged
        states (`stepping.LinearPredictor`) instead of the last one."""
        from petsc4py import PETSc

        self.model, self.options = model, options
        self.predictor = LinearPredictor(model, predictor)
        self.J = model.create_matrix()
        self.b = model.create_vector()
        self.x = model.create_vector()
        self.last_converged = model.create_vector()
        snes = PETSc.SNES().create(model.cmesh.comm)
        snes.setOptionsPrefix(OPTIONS_PREFIX)
        db = PETSc.Options()
        for key, value in options.to_petsc().items():
            db[OPTIONS_PREFIX + key] = value
        snes.setFunction(lambda s, x, b: model.residual(x, b), self.b)
        snes.setJacobian(lambda s, x, J, P: model.jacobian(x, J), self.J, self.J)
        snes.setFromOptions()
        snes.getKSP().setFromOptions()
        snes.setConvergenceTest(self._converged)
        snes.setConvergenceHistory(length=options.max_iterations + 1, reset=True)
        if options.linear_solver == "gmres-gamg":
            self.nullspace, self._nullspace_storage = rigid_body_modes(model.V)
            self.J.setNearNullSpace(self.nullspace)
        self.snes = snes

    def _converged(self, snes, it, norms):
        """PETSc's norm test plus a stagnation test, so a hopeless step fails fast (and the
        load stepping cuts back) instead of creeping along with tiny line-search steps."""
        from petsc4py import PETSc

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
        from petsc4py import PETSc

        self._why = ""
        u = self.model.u.x.petsc_vec
        u.copy(self.x)
        u.copy(self.last_converged)
        self.predictor.predict(self.x)
        try:
            self.snes.solve(None, self.x)
        except Exception as err:  # a PETSc error inside the callbacks (e.g. a NaN) counts as divergence
            return self._failed(f"PETSc error: {str(err).splitlines()[0]}")
        reason = self.snes.getConvergedReason()
        history = [float(r) for r in self.snes.getConvergenceHistory()[0]]
        if reason > 0 and all(np.isfinite(history)):
            self.model._set_state(self.x)
            self.predictor.accept(self.x)
            return StepResult(True, self.snes.getIterationNumber(), snes_reason_name(reason), history)
        why = snes_reason_name(reason)
        if reason == PETSc.SNES.ConvergedReason.DIVERGED_DTOL and getattr(self, "_why", ""):
            why = f"{why} ({self._why})"
        return self._failed(why, history)

    def _failed(self, reason, history=()):
        # the callbacks overwrote model.u with trial states: restore the last converged one
        self.model._set_state(self.last_converged)
        return StepResult(False, self.snes.getIterationNumber(), reason, list(history))
