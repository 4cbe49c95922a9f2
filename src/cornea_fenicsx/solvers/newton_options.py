"""Newton's method on the cornea model: its options (pure Python, validated with the scene).

Linear solvers: 'lu' (MUMPS, default: the tangent is indefinite-prone, so no Cholesky/CG) or
'gmres-gamg' (GMRES + GAMG with the rigid-body near-nullspace, for large meshes). Any PETSc
option can be added (scene `solver.newton.petsc_options`, or `--set`); each solver sets them
under its own prefix (`petsc_options.py`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..validation import require, require_choice, require_integer, require_number

LINEAR_SOLVERS = ("lu", "gmres-gamg")
LINE_SEARCHES = ("bt", "basic", "l2", "cp")


@dataclass(frozen=True)
class NewtonOptions:
    """SNES settings. Converged when ||R||_2 <= max(atol, rtol ||R_0||_2) (R_0 at the step's start).

    jacobian_lag: rebuild the Jacobian (and its LU) every this many iterations of a step
    (PETSc -snes_lag_jacobian; every step starts with a fresh one). 1 is Newton's method;
    2 trades quadratic convergence for fewer factorisations: more iterations, less time
    (measured in docs/performance.md)."""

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
            require_number(v, name, f"must be a number in [0, 1) (got {v!r})", 0, 1, hi_open=True)
        for name in ("max_iterations", "stagnation_window", "jacobian_lag"):
            v = getattr(self, name)
            require_integer(v, name, f"must be an integer >= 1 (got {v!r})", 1)
        require_choice(self.linear_solver, "linear_solver", LINEAR_SOLVERS)
        require_choice(self.line_search, "line_search", LINE_SEARCHES)
        require(isinstance(self.petsc_options, dict), "petsc_options", "must be a table of PETSc option = value")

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
