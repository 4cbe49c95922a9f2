"""Two guards on DR's steps where the collagen stiffens exponentially (`solver.py`, "Step
length"; measured in docs/dynamic-relaxation.md).

A mass built from the tangent bounds the stiffness *at the state it was built on*. A fibril's
stiffness changes e-fold per ~0.016 of strain (k2 = 4000), so a step that stretches some
fibril much further runs into a stiffness no mass of the old state bounds. Near a soft region
(the keratoconus cone, d = 1: bulk modulus only) the V-cycle mass makes the first steps from
rest as long as Newton's, and such steps grew ‖R‖ 1e139-fold within ten iterations.

* **The strain limit.** A step Δu = Δt v that would change some truss's stretch by more than
  ``strain_limit`` is shortened to that change: v and the momentum p are scaled by one factor
  α < 1. That only removes kinetic energy (p = M v still holds), so it cannot destabilise the
  scheme; the residual is evaluated matrix-free as always.
* **A new mass once a stiffening transient has settled.** Rule (a) makes the V-cycle mass
  heavier in place when the steps meet a stiffer tissue than the one it was built on. That
  keeps the transient stable, but the heavier mass then slows the whole tail: the slowest
  mode's ω₀ falls like 1/√(mass). Once ‖R‖₂ has fallen ``SETTLED``-fold from where the
  first stiffening was needed, the mass is built again at the state reached, whose tangent
  knows the stiffened collagen (the keratoconus demo's first level: 173 → 110 iterations).
"""

from __future__ import annotations

from typing import Callable, Optional

from petsc4py import PETSc

from .state import SolveState

# ‖R‖₂ when a stiffened mass is replaced over ‖R‖₂ at its first stiffening. A new V-cycle costs
# ~10 iterations; a heavier mass kept creeps (ω₀ ∝ 1/√mass). One level from rest to 15 mmHg,
# 26 x 3, 60 x 5, 120 x 5: 103, 96, 79 iterations with 0.1; 123, 143, 95 with 1e-2 (the 60 x 5
# mass 4.7x heavier after a jump, then 50 iterations at a rate of 0.93); 0.3 and 1e-3 were no
# better on keratoconus (docs/dynamic-relaxation.md, "Step length")
SETTLED = 0.1

LimitedFractionFn = Callable[[PETSc.Vec, PETSc.Vec, float], float]


def limit_step(s: SolveState, limited_fraction: Optional[LimitedFractionFn], limit: float) -> None:
    """Scale v^{n+½} (and p, the kinetic energy) so that u + Δt v changes no truss's stretch
    by more than `limit` (0 or no callback: no limit)."""
    if limited_fraction is None or limit <= 0.0:
        return
    s.v.copy(s.work)
    s.work.scale(s.dt)
    alpha = limited_fraction(s.u, s.work, limit)
    if not alpha < 1.0:  # also a non-finite step: the jump test takes that step back
        return
    s.v.scale(alpha)
    s.p.scale(alpha)
    s.ke *= alpha * alpha
    if s.ke_hist:
        s.ke_hist[-1] = s.ke
    s.limited += 1


def note_stiffening(s: SolveState) -> None:
    """Rule (a) made the current mass heavier: remember ‖R‖₂ at its first stiffening."""
    if s.stiffened_at is None:
        s.stiffened_at = s.rnorm


def settled(s: SolveState) -> bool:
    """The mass was made heavier by rule (a) and ‖R‖₂ has since fallen SETTLED-fold: time
    for a mass of the state reached."""
    return s.stiffened_at is not None and s.rnorm <= SETTLED * s.stiffened_at
