"""What arc-length continuation reports: per converged step an `ArcStep`, per limit point a
`LimitPoint`, per trace an `ArcTrace`. Plain data (no PETSc objects), so the workflow layer
can write them as they come and a restart needs nothing of them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional


@dataclass(frozen=True)
class LimitPoint:
    """A load extremum (dλ/ds = 0) between two converged steps, refined along the arc.

    load_parameter  the load at the best refined equilibrium (the load parameter's units)
    metric          the solver's displacement metric there (the state's ∞-norm by default, mm)
    step            the index of the step whose arc holds it (it lies between step − 1 and step)
    kind            "maximum" | "minimum" of the load along the path
    arc_length      its distance from point step − 1 (the arc length of that refining step)
    load_error      the estimated |load − exact extremum| (from the slope of dλ/ds)
    evaluations     arc steps the refinement took
    refined         whether the estimate met limit_tolerance
    """

    load_parameter: float
    metric: float
    step: int
    kind: str
    arc_length: float
    load_error: float
    evaluations: int
    refined: bool


@dataclass(frozen=True)
class BifurcationPoint:
    """Where the tangent's negative-pivot count changed between two converged steps with no
    load extremum (an eigenvalue crossed zero: a bifurcation), bracketed by bisection on the arc.

    load_parameter  the middle of the final bracket's loads
    load_bracket    (load, load) of the two equilibria that bracket it, the counts differing
    metric          the solver's displacement metric at the bracket's earlier end (mm)
    step            the index of the step whose arc holds it
    arc_length      its distance from point step − 1 (the middle of the final bracket)
    pivots          (before, after): the counts on either side
    evaluations     arc steps the bisection took
    refined         whether the bracket's loads met limit_tolerance
    The branch that bifurcates is not followed: the path goes on along the one it was on."""

    load_parameter: float
    load_bracket: tuple
    metric: float
    step: int
    arc_length: float
    pivots: tuple
    evaluations: int
    refined: bool


@dataclass(frozen=True)
class ArcStep:
    """One step of the path.

    step              its index (1 for the first step from the start point)
    converged         False: no convergence after cut-backs to min_arc_length (the model keeps
                      the last converged state and load; `reason` says why)
    load_parameter    the load at the converged point (or, on failure, the last converged one)
    arc_length        the arc length that converged (load units; see options.py)
    iterations        corrector iterations of the converged attempt
    residual_norms    ‖R‖₂ of the converged attempt, predictor first
    cutbacks          failed attempts before it (each halved the arc length)
    negative_pivots   of the LDLᵀ factorisation of the tangent at the point (None: unknown)
    stable            negative_pivots == 0 (None: unknown)
    load_direction    the sign of dλ/ds at the point, +1 or −1 (going on, the load rises / falls)
    limit_point       the limit point refined between the previous point and this one, if any
    bifurcation       the negative-pivot count changed without a load extremum between them
    bifurcation_point its bisection (`BifurcationPoint`), when bifurcation
    metric            the solver's displacement metric at the point (mm)
    on_target         the point lies on target_load (the crossing step was redone so)
    reason            why the step failed, or "" when it converged
    """

    step: int
    converged: bool
    load_parameter: float
    arc_length: float
    iterations: int
    residual_norms: list
    cutbacks: int
    negative_pivots: Optional[int]
    stable: Optional[bool]
    load_direction: int
    limit_point: Optional[LimitPoint]
    bifurcation: bool
    metric: float
    on_target: bool = False
    reason: str = ""
    bifurcation_point: Optional[BifurcationPoint] = None

    @property
    def is_limit(self) -> bool:
        """A limit point lies between the previous point and this one."""
        return self.limit_point is not None


@dataclass
class ArcTrace:
    """A whole trace: its steps (converged ones, then a failed one if it failed), the limit
    points found, and why it ended ("target_load reached", "max_displacement reached",
    "max_steps reached", or the failure)."""

    steps: list = field(default_factory=list)
    limit_points: list = field(default_factory=list)
    bifurcation_points: list = field(default_factory=list)
    reason: str = ""
    converged: bool = True
