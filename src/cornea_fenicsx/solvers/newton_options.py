"""Newton's method on the cornea model: its options (pure Python, validated with the scene).

Linear solvers (all direct ones MUMPS):
- 'direct' (default): LDLᵀ where the model's tangent is symmetric (`Model.tangent_is_symmetric`:
  limbus clamped or pinned), LU where it is not (roller);
- 'ldlt': MUMPS's symmetric indefinite factorisation (PETSc pc 'cholesky'; the tangent may be
  indefinite, so no CG) with METIS ordering (ICNTL(7) = 5: MUMPS's automatic choice for it,
  AMF, made it slower than LU). Half LU's factor entries and flops on the healthy demo
  (docs/performance.md). Refused (InputError, when `NewtonSolver` is built) on a model whose
  tangent is not symmetric;
- 'lu': MUMPS LU, always;
- 'gmres-gamg': GMRES + GAMG with the rigid-body near-nullspace, for large meshes; its level
  smoothers are Chebyshev + SOR (PETSc's default Jacobi took 3x the Krylov iterations and 2x
  the time, docs/performance.md). Its
  tolerance per Newton iteration follows `linear_tolerance`: "fixed" (default) solves every
  system to ksp_rtol = `linear_rtol` (default 1e-3: Newton's own tolerance, not the linear
  solves', sets the answer; 1e-3 was the fastest of 1e-10 ... 1e-1 at 17k-263k dofs, 1.3x
  faster than LU at 263k, docs/performance.md); "eisenstat-walker" ties it to the nonlinear
  residual's decrease
  (PETSc -snes_ksp_ew, version 1, with rtol0 = 0.01 and rtolmax = 0.1: PETSc's 0.3 and 0.9
  gave directions the line search could not use from the unloaded cornea). Newton's final
  accuracy is unchanged; whether it pays depends on the mesh (docs/performance.md: 3.5x fewer
  Krylov iterations at 26x3, more Newton and Krylov iterations at 52x5).
- 'auto': the workflow's choice, made before the solver is built (workflows/memory.py): 'direct'
  up to 100k dofs where its factor fits in memory, else 'gmres-gamg' (the faster beyond that,
  benchmarks/scale.py). A NewtonSolver is never given 'auto'.
Any PETSc option can be added (scene `solver.newton.petsc_options`, or `--set`); each solver
sets them under its own prefix (`petsc_options.py`), and they override the above.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import InputError
from ..validation import require, require_choice, require_integer, require_number

LINEAR_SOLVERS = ("auto", "direct", "lu", "ldlt", "gmres-gamg")
LINE_SEARCHES = ("bt", "basic", "l2", "cp")
LINEAR_TOLERANCES = ("eisenstat-walker", "fixed")


@dataclass(frozen=True)
class NewtonOptions:
    """SNES settings. Converged when ||R||_2 <= max(atol, rtol ||R_0||_2) (R_0 at the step's start).

    jacobian_lag: rebuild the Jacobian (and its factorisation) every this many iterations of a step
    (PETSc -snes_lag_jacobian; every step starts with a fresh one). 1 is Newton's method;
    2 trades quadratic convergence for fewer factorisations: more iterations, less time
    (measured in docs/performance.md).
    jacobian_reuse: keep the last Jacobian (and its factorisation or preconditioner) for the next
    iteration when the last iteration cut ||R||_2 by this factor or more (`NewtonSolver._jacobian`):
    chord steps where Newton is already converging fast. 0 evaluates one every iteration
    (Newton's method, quadratic convergence). The default 0.1 reached the same states with
    about half the factorisations on the demos (docs/performance.md)."""

    rtol: float = 1e-10
    atol: float = 1e-12                # N
    max_iterations: int = 25
    stagnation_window: int = 6         # diverged if ||R|| fell by < 10 % over this many iterations
    jacobian_lag: int = 1
    jacobian_reuse: float = 0.1
    linear_solver: str = "direct"
    line_search: str = "bt"
    linear_tolerance: str = "fixed"
    linear_rtol: float = 1e-3          # the iterative solver's relative tolerance ("fixed")
    petsc_options: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in ("rtol", "atol", "jacobian_reuse"):
            v = getattr(self, name)
            require_number(v, name, f"must be a number in [0, 1) (got {v!r})", 0, 1, hi_open=True)
        require_number(self.linear_rtol, "linear_rtol", f"must be a number in (0, 1) (got {self.linear_rtol!r})",
                       0, 1, lo_open=True, hi_open=True)
        for name in ("max_iterations", "stagnation_window", "jacobian_lag"):
            v = getattr(self, name)
            require_integer(v, name, f"must be an integer >= 1 (got {v!r})", 1)
        require_choice(self.linear_solver, "linear_solver", LINEAR_SOLVERS)
        require_choice(self.line_search, "line_search", LINE_SEARCHES)
        require_choice(self.linear_tolerance, "linear_tolerance", LINEAR_TOLERANCES)
        require(isinstance(self.petsc_options, dict), "petsc_options", "must be a table of PETSc option = value")

    def factorisation(self, symmetric: bool) -> str | None:
        """The direct factorisation this solver uses on a model whose tangent is (not) symmetric:
        'ldlt', 'lu', or None (an iterative solver). InputError for 'ldlt' on a tangent that is
        not symmetric (LDLᵀ would factor its upper triangle only: a wrong Newton direction)."""
        if self.linear_solver == "direct":
            return "ldlt" if symmetric else "lu"
        if self.linear_solver == "ldlt" and not symmetric:
            raise InputError("solver.newton.linear_solver", "'ldlt' needs a symmetric tangent (limbus "
                             "clamped or pinned); use 'direct' or 'lu'")
        return self.linear_solver if self.linear_solver in ("lu", "ldlt") else None

    def to_petsc(self, symmetric: bool) -> dict:
        """The PETSc options (keys without a prefix) for a model whose tangent is `symmetric`
        (`Model.tangent_is_symmetric`); the scene's petsc_options override them."""
        if self.linear_solver == "auto":
            raise ValueError("linear_solver 'auto' is resolved by the workflow before a solver is built")
        factorisation = self.factorisation(symmetric)
        opts = {"snes_type": "newtonls", "snes_linesearch_type": self.line_search,
                "snes_rtol": self.rtol, "snes_atol": self.atol, "snes_stol": 0.0,
                "snes_max_it": self.max_iterations, "snes_divergence_tolerance": -1,
                "snes_lag_jacobian": self.jacobian_lag}
        if factorisation == "lu":
            opts.update({"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"})
        elif factorisation == "ldlt":
            opts.update({"ksp_type": "preonly", "pc_type": "cholesky", "pc_factor_mat_solver_type": "mumps",
                         "mat_mumps_icntl_7": 5})
        else:
            opts.update({"ksp_type": "gmres", "ksp_rtol": self.linear_rtol, "ksp_max_it": 3000,
                         "ksp_gmres_restart": 100, "pc_type": "gamg", "mg_levels_pc_type": "sor"})
            if self.linear_tolerance == "eisenstat-walker":
                opts.update({"snes_ksp_ew": None, "snes_ksp_ew_rtol0": 0.01, "snes_ksp_ew_rtolmax": 0.1})
        opts.update({str(k): v for k, v in self.petsc_options.items()})
        return opts
