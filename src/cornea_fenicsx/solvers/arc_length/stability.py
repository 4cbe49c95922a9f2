"""What the converged points of a path say about it: limit points and bifurcations, and the
refinement of a limit point (pure Python; the solver supplies the path's values).

At a converged point the path's tangent is σ (t, 1), t = K⁻¹f, σ = ±1 the direction the path
goes on (the sign that keeps the tangent along the step just taken). dλ/ds = σ/‖(t, 1)‖
(`constraint.ArcMetric.load_rate`) is continuous along a smooth path and vanishes at a load
extremum, where ‖t‖ → ∞ and σ flips. Hence:

- a **limit point** lies between two consecutive points where σ differs (the load increment
  changes sign), and it is refined as the zero of dλ/ds along the arc from the earlier point;
- a **bifurcation point** lies between them where the number of negative pivots of the LDLᵀ
  factors (the tangent's negative eigenvalues) changes while σ does not: an eigenvalue of K
  crossed zero with no load extremum (a symmetric tangent crosses singularity at a limit
  point too, with the count then changing by one as well).
"""

from __future__ import annotations

import math


def classify(sign_before: int, sign_after: int, pivots_before, pivots_after) -> tuple[bool, bool]:
    """(limit point, bifurcation point) between two consecutive converged points."""
    limit = sign_before != sign_after
    known = pivots_before is not None and pivots_after is not None
    return limit, (known and pivots_before != pivots_after and not limit)


class LimitBracket:
    """The Illinois variant of regula falsi for the zero of τ(s) = dλ/ds on the arc from the
    point before a limit point, s the arc length of a step from it. τ has opposite signs at
    the ends, is smooth and has a simple zero, so the iteration converges superlinearly while
    keeping the zero bracketed (plain regula falsi stalls with one end fixed; Illinois halves
    the value kept at that end).

    Near the zero λ(s) ≈ λ* + τ'(s − s*)²/2 and τ ≈ τ'(s − s*), so a point with rate τ misses
    the extremal load by τ²/(2|τ'|): the error estimate, with τ' the bracket's secant slope."""

    def __init__(self, s0: float, tau0: float, s1: float, tau1: float):
        self.a, self.b = [s0, tau0, tau0], [s1, tau1, tau1]  # s, weighted τ, true τ

    def next(self) -> float:
        """The next arc length to try: the secant root, kept strictly inside the bracket."""
        (sa, ta, _), (sb, tb, _) = self.a, self.b
        s = sb - tb * (sb - sa) / (tb - ta)
        lo, hi = min(sa, sb), max(sa, sb)
        margin = 1e-3 * (hi - lo)
        return min(max(s, lo + margin), hi - margin)

    def update(self, s: float, tau: float) -> None:
        if (tau < 0) != (self.b[2] < 0):
            self.a = self.b
        else:
            self.a[1] *= 0.5
        self.b = [s, tau, tau]

    @property
    def width(self) -> float:
        return abs(self.b[0] - self.a[0])

    def slope(self) -> float:
        """τ′ estimated by the secant of the true end values."""
        return (self.b[2] - self.a[2]) / (self.b[0] - self.a[0])

    def load_error(self, tau: float) -> float:
        """Estimated |λ − λ*| at a point of rate τ."""
        slope = self.slope()
        return math.inf if slope == 0 or not math.isfinite(slope) else tau * tau / (2.0 * abs(slope))
