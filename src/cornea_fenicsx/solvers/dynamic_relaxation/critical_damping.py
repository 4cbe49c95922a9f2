"""The viscous damping that critically damps a mode of the *discrete* DR recurrence (pure Python).

`solver.py` integrates M ü + c M u̇ = R by central differences with the damping averaged over
the step. For one mode λ = ω² of M⁻¹K, with μ = λΔt², x = cΔt and the stiffness damping β
(`stiffness_damping.py`: force R − β(T^n − T^{n−1})), the displacements obey

    u^{n+1} = (1 + a − (1 + β)μ') u^n − (a − βμ') u^{n−1},   a = (2 − x)/(2 + x),
                                                             μ' = 2μ/(2 + x),

whose characteristic polynomial z² − (1 + a − (1 + β)μ') z + (a − βμ') has a double root (the
mode critically damped, the fastest decay one damping can give it) where

    x² + 2βμ x + 4βμ + (2 − (1 + β)μ)² − 4 = 0,   i.e.  x = √(μ(4 − μ))  for β = 0.

c = 2ω is that root only as ωΔt → 0: x = 2ωΔt √(1 − ω²Δt²/4). Above it the slow root
separates fast: with the V-cycle mass the slowest mode has ωΔt ≈ 0.45 in the tail of a solve,
where c = 2ω gives it the root 0.687 and this damping, 2.6 % lighter, 0.620 (the slow root of
an over-damped mode moves like the square root of the excess damping). Measured, the keratoconus demo
took 602 DR iterations against 634, the healthy ramp 739 against 767, one level to 15 mmHg on
120 × 5 (67k dofs) 72 against 79, at 255k 94 against 101, at 1M 151 as before
(docs/dynamic-relaxation.md, "Damping").

Only in a solve's tail: ‖R‖₂ < TAIL ‖R⁰‖₂ and the Rayleigh ω₀ steady (`steady`: Δu is then one
mode, so ω₀ is its frequency); elsewhere c = 2ω, on the over-damped side. From the first step
the lighter damping let the steps from rest overshoot into stiffening collagen (60 × 5: 124
iterations against 96, a step taken back and a 1.6× heavier mass); with the residual test
alone the 1M level entered the "tail" within a transient and took 188 iterations against 151.
"""

from __future__ import annotations

import math
from typing import Optional

TAIL = 0.1  # ‖R‖₂ below this fraction of the solve's ‖R⁰‖₂: the discrete critical damping ...
STEADY_WINDOW, STEADY_TOL = 3, 0.02  # ... while the last 3 steps' ω₀ agree to 2 %


def steady(omegas: list, window: int = STEADY_WINDOW, tol: float = STEADY_TOL) -> bool:
    """The last `window` + 1 Rayleigh ω₀ agree to `tol` (relative): Δu has become one mode."""
    recent = omegas[-window - 1:]
    if len(recent) <= window or not min(recent) > 0.0:
        return False
    return max(recent) - min(recent) <= tol * min(recent)


def critical_damping(omega_dt: float, beta: float = 0.0) -> Optional[float]:
    """cΔt ≥ 0 that critically damps the mode ωΔt = omega_dt of the recurrence (module
    docstring), with stiffness damping β ≥ 0; None where no cΔt ≥ 0 does (β alone over-damps
    the mode, or it is beyond the stability limit)."""
    mu = omega_dt * omega_dt
    discriminant = (beta * mu) ** 2 - 4.0 * beta * mu + 4.0 - (2.0 - (1.0 + beta) * mu) ** 2
    x = math.sqrt(discriminant) - beta * mu if discriminant >= 0.0 else -1.0
    return x if x >= 0.0 else None


def viscous_damping(omega_dt: float, beta: float, in_tail: bool) -> float:
    """cΔt of the step for the mode ωΔt: 2ωΔt in a solve's transient, the discrete critical
    damping in its tail (2ωΔt where none exists)."""
    critical = critical_damping(omega_dt, beta) if in_tail else None
    return 2.0 * omega_dt if critical is None else critical
