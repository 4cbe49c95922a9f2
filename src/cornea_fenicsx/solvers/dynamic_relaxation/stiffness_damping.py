"""Stiffness-proportional damping of dynamic relaxation: ``stiffness_damping`` = β (pure Python).

With β > 0 the force in both recurrences is R^n − β(T^n − T^{n−1}), i.e. a damping force
βΔt K v^{n−½} (lagged, so still explicit and matrix-free: T^n − T^{n−1} = r^n − r^{n−1} is
at hand). A mode λ = ω² of M⁻¹K is damped by c + βΔtω²: the top of the spectrum hard, the
slow modes hardly. The scheme is stable for λΔt² ≤ 4/(1 + 2β) (any c), so the masses are
made (1 + 2β) heavier (``stability_factor``). Why: with the V-cycle mass the modes are close
(κ ~ 20–800) and, damped only by c, the top ones never die out first. Δu stays a mix, the
Rayleigh quotient reads the top (ω₀Δt ≈ 1.3–1.9) and c = 2ω₀ over-damps the slow modes ~3×
(docs/dynamic-relaxation.md). With the top damped by β, Δu turns into the slowest mode and
the quotient finds it (ω₀Δt ≈ 0.05–0.3). A lighter c alone lets the top grow instead. The
first step from rest, and the first after a restart, have no previous residual and no β term.
Unset with the V-cycle mass, β is automatic: 0 until a window of BETA_WINDOW iterations shows
‖R‖ falling at less than OVERDAMPED·ω₀ (the Rayleigh ω₀), then the option's default β with the
mass made heavier to match (`_switch_on_stiffness_damping`). Only windows in the tail count
(‖R‖ < TAIL ‖R⁰‖, a window after the last start from rest or change of mass): at 255k dofs
the first sub-step's transient from the unloaded state looked over-damped and switched β on,
costing 1.35× the iterations. Where κ is small the quotient is right without β, and the
lighter mass is the faster one.
"""

from __future__ import annotations

import math

import numpy as np

BETA_WINDOW = 40   # iterations between the automatic β's over-damping tests
OVERDAMPED = 0.25  # ... which switch β on when ‖R‖ falls at < OVERDAMPED ω₀ per unit time,
TAIL = 1e-2        # ... once ‖R‖ < TAIL ‖R⁰‖: the first transient of a solve (from the unloaded
                   # state it can plateau while the mass stiffens) is no mode's decay


def overdamped(residual_norms: list, omegas: list, dt: float, window: int = BETA_WINDOW) -> bool:
    """Whether the last `window` iterations show the slow modes over-damped: ‖R‖ (one norm per
    iteration, the last window + 1 of them used) fell at less than OVERDAMPED times the median
    Rayleigh ω₀ of those iterations, per unit fictitious time. Critical damping of the mode ω₀
    would make it fall at about ω₀."""
    norms, recent = residual_norms[-window - 1:], omegas[-window:]
    if len(norms) <= window or not recent or not norms[-1] > 0.0 or not norms[0] > 0.0:
        return False
    rate = math.log(norms[0] / norms[-1]) / (window * dt)
    return rate < OVERDAMPED * float(np.median(recent))
