"""Options of arc-length continuation (pure Python: validated with the scene, no PETSc needed).
The algorithm they steer is described in `solver.py`.

Arc lengths are fractions of |target_load|, so the options carry no units but the target's
(and max_displacement's): the arc length is measured in load units, normalised so that on
the linear start of the path an arc length Δs raises the load by Δs·|target_load| whatever
psi is (`solver.py`: the constraint). A restart keeps its meaning (it does not depend on
where the path was started)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

from ...errors import InputError
from ...validation import in_range, is_finite, require, require_choice, require_integer, require_number

STABILITY = ("inertia", "none")


@dataclass(frozen=True)
class ArcLengthOptions:
    """Options of :class:`ArcLengthSolver`.

    target_load         the load parameter at which the path ends (its units: MPa for the
                        cornea's IOP), finite and ≠ 0. The step that crosses it is redone
                        under load control so that the last point lies on it exactly. None in
                        a scene: the run sets it (its last IOP level); the solver needs it.
    initial_arc_length  the first step's arc length, a fraction of |target_load|, > 0.
    min_arc_length      cut-backs halve the arc length down to this (fraction of
                        |target_load|), then the step fails; 0 < min ≤ initial ≤ max.
    max_arc_length      the adaptation never grows it beyond this (fraction of |target_load|).
    rtol, atol          a corrector has converged when ‖R‖₂ ≤ max(atol, rtol·|target_load|·‖f‖₂)
                        (f the load vector at the trace's start: a force scale that does not
                        vanish where the path crosses zero load, as the von Mises truss does);
                        rtol in [0, 1), atol ≥ 0 (N), not both 0.
    max_iterations      corrector iterations per arc step (each one tangent, one factorisation,
                        two back-solves) before the step is cut back, ≥ 1.
    desired_iterations  the adaptation aims at this many: the next arc length is the last one
                        × sqrt(desired/actual), clipped to [1/growth_limit, growth_limit] (never
                        > 1 after a cut-back), 1 ≤ desired ≤ max_iterations.
    growth_limit        the largest change of the arc length from one step to the next, ≥ 1.
    psi                 weight of the load term in the constraint, ≥ 0: 1 spherical (Crisfield),
                        0 cylindrical (the displacement norm alone).
    stability           "inertia": count the negative pivots of the LDLᵀ factorisation at each
                        converged point (MUMPS; stable ⇔ 0) | "none" (not counted). Unknown
                        (None) anyway when the tangent is not symmetric (LU).
    limit_tolerance     a limit point's load is refined until its estimated error is below
                        limit_tolerance·|load|, in (0, 1).
    max_refinements     arc steps spent refining one limit point, ≥ 0 (0: only detect it).
    max_steps           the trace ends after this many converged steps, ≥ 1.
    max_displacement    None, or > 0: the trace ends once the solver's displacement metric (the
                        state's ∞-norm unless the solver is given another) reaches it (mm).
    petsc_options       PETSc options (keys without prefix) overriding the direct solver's.
    """

    target_load: Optional[float] = None
    initial_arc_length: float = 0.05
    min_arc_length: float = 1e-6
    max_arc_length: float = 0.25
    rtol: float = 1e-10
    atol: float = 1e-13
    max_iterations: int = 12
    desired_iterations: int = 4
    growth_limit: float = 2.0
    psi: float = 1.0
    stability: str = "inertia"
    limit_tolerance: float = 1e-8
    max_refinements: int = 30
    max_steps: int = 1000
    max_displacement: Optional[float] = None
    petsc_options: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.target_load is not None:
            require(is_finite(self.target_load) and self.target_load != 0, "target_load",
                    f"a finite number != 0, in the load parameter's units (got {self.target_load!r})")
        for name in ("initial_arc_length", "min_arc_length", "max_arc_length"):
            require_number(getattr(self, name), name,
                           f"a finite number > 0, a fraction of |target_load| (got {getattr(self, name)!r})",
                           0, lo_open=True)
        require(self.min_arc_length <= self.initial_arc_length <= self.max_arc_length, "initial_arc_length",
                "min_arc_length <= initial_arc_length <= max_arc_length")
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            require(in_range(v, 0, 1, hi_open=True) if name == "rtol" else in_range(v, 0), name,
                    f"a finite number {'in [0, 1)' if name == 'rtol' else '>= 0'} (got {v!r})")
        require(self.rtol != 0 or self.atol != 0, "rtol", "rtol and atol must not both be 0")
        require_integer(self.max_iterations, "max_iterations", f"an integer >= 1 (got {self.max_iterations!r})", 1)
        require_integer(self.desired_iterations, "desired_iterations",
                        f"an integer in 1..max_iterations (got {self.desired_iterations!r})", 1,
                        self.max_iterations)
        require_number(self.growth_limit, "growth_limit", f"a finite number >= 1 (got {self.growth_limit!r})", 1)
        require_number(self.psi, "psi", f"a finite number >= 0 (got {self.psi!r})", 0)
        require_choice(self.stability, "stability", STABILITY, '"inertia" | "none"')
        require_number(self.limit_tolerance, "limit_tolerance",
                       f"a number in (0, 1) (got {self.limit_tolerance!r})", 0, 1, lo_open=True, hi_open=True)
        require_integer(self.max_refinements, "max_refinements", f"an integer >= 0 (got {self.max_refinements!r})", 0)
        require_integer(self.max_steps, "max_steps", f"an integer >= 1 (got {self.max_steps!r})", 1)
        if self.max_displacement is not None:
            require_number(self.max_displacement, "max_displacement",
                           f"none, or a finite number > 0 (mm) (got {self.max_displacement!r})", 0, lo_open=True)
        if not isinstance(self.petsc_options, dict):
            raise InputError("petsc_options", "a table of PETSc option = value")

    def arc_lengths(self) -> tuple[float, float, float]:
        """(initial, min, max) arc lengths in the load parameter's units."""
        if self.target_load is None:
            raise ValueError("ArcLengthOptions.target_load is not set")
        scale = abs(float(self.target_load))
        return self.initial_arc_length * scale, self.min_arc_length * scale, self.max_arc_length * scale

    def next_arc_length(self, arc_length: float, iterations: int, cut_back: bool) -> float:
        """The arc length after a step of `arc_length` converged in `iterations` (absolute units):
        × sqrt(desired/actual), at most growth_limit (0 iterations: the predictor was already an
        equilibrium, grow fully), at least 1/growth_limit, never growing after a cut-back."""
        factor = self.growth_limit if iterations <= 0 else math.sqrt(self.desired_iterations / iterations)
        factor = min(max(factor, 1.0 / self.growth_limit), self.growth_limit)
        if cut_back:
            factor = min(factor, 1.0)
        _, lo, hi = self.arc_lengths()
        return min(max(arc_length * factor, lo), hi)

    def to_petsc(self, symmetric: bool) -> dict:
        """The direct solver's PETSc options (keys without prefix): MUMPS LDLᵀ (Cholesky on the
        symmetric indefinite tangent, METIS ordering: ICNTL(7) = 5, as Newton's 'ldlt') where the
        tangent is symmetric, else LU. For the inertia, ICNTL(13) = 1 keeps MUMPS's root front off
        ScaLAPACK: otherwise, in parallel, INFOG(12) (the negative pivots) misses that front's
        pivots, and PETSc's MatGetInertia refuses (tested in tests/solvers). The petsc_options
        override all of these."""
        opts = {"ksp_type": "preonly", "pc_factor_mat_solver_type": "mumps"}
        if symmetric:
            opts.update({"pc_type": "cholesky", "mat_mumps_icntl_7": 5})
            if self.stability == "inertia":
                opts["mat_mumps_icntl_13"] = 1
        else:
            opts["pc_type"] = "lu"
        opts.update({str(k): v for k, v in self.petsc_options.items()})
        return opts
