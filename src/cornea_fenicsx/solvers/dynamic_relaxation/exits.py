"""Why a dynamic-relaxation solve stops at its current iterate (`solver.py`, "Termination"):
converged, diverged, out of iterations, or given up early because it is clear that it would be."""

from __future__ import annotations

import math
from typing import Optional

from .options import DynamicRelaxationOptions
from .state import SolveState


def exit_reason(s: SolveState, o: DynamicRelaxationOptions) -> Optional[str]:
    """Why the loop stops at the current iterate, or None to go on."""
    if not math.isfinite(s.rnorm):
        return "diverged: residual norm is not finite"
    if s.rnorm > o.divergence_factor * s.r0:
        return f"diverged: residual norm grew by more than {o.divergence_factor:g}x"
    if s.rnorm <= s.tol:
        return "converged"
    if s.it >= o.max_iterations:
        return "max_iterations"
    return give_up_reason(s, o)


def give_up_reason(s: SolveState, o: DynamicRelaxationOptions) -> Optional[str]:
    """Fail early rather than at max_iterations: when the best ‖R‖₂ has not fallen by 10 %
    for stagnation_iterations, or (every rate_window iterations) when its rate since the
    last test predicts an overrun. Updates the references of both tests."""
    if s.rnorm < 0.9 * s.best:
        s.best, s.best_it = s.rnorm, s.it
    elif s.it - s.best_it >= o.stagnation_iterations:
        return (f"stagnated: ||R|| fell by less than 10 % in "
                f"{o.stagnation_iterations} iterations")
    if s.it - s.rate_it < s.rate_window:
        return None
    needed = iterations_needed(s.rate_best, min(s.best, s.rnorm), s.it - s.rate_it, s.tol)
    if s.it + needed > o.max_iterations:
        return (f"converging too slowly: ~{needed:.3g} more iterations needed "
                f"at the rate of the last {s.it - s.rate_it} (max_iterations {o.max_iterations})")
    s.rate_it, s.rate_best = s.it, min(s.best, s.rnorm)
    return None


def iterations_needed(before: float, now: float, window: int, tol: float) -> float:
    """Iterations to bring ‖R‖ from `now` to `tol` at the geometric rate seen over the last
    `window` iterations (from `before`); 0 when it did not fall (the stagnation test's case)."""
    if not now < before:
        return 0.0
    return math.log(now / tol) / (math.log(before / now) / window) if now > tol else 0.0
