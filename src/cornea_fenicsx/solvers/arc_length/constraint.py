"""The arc-length constraint and its metric, on scalars (the solver supplies the dot products).

A path point is (u, λ). Its increment (Δu, Δλ) from the last converged point has the length

    ‖(Δu, Δλ)‖² = (ΔuᵀΔu / ū² + ψ² Δλ²) / (1 + ψ²),

ū = ‖K₀⁻¹ f₀‖₂ the displacement per unit load on the linear start of the path (fixed for a
trace, and kept by a restart). Why this form: Δu/ū is a displacement expressed in load units,
so both terms have the load's units and ψ is a pure number (ψ = 1 weighs them alike at the
start, ψ = 0 is the cylindrical constraint); dividing by 1 + ψ² makes an arc length Δs a load
increment Δs on the linear start whatever ψ. The constraint of a step is ‖(Δu, Δλ)‖ = Δs
(Crisfield's spherical form; ψ only rescales the load axis).
"""

from __future__ import annotations

import math


class ArcMetric:
    """The inner product above, for ψ = `psi` and ū = `scale` (the displacement per unit load)."""

    def __init__(self, psi: float, scale: float):
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"displacement scale must be finite and > 0 (got {scale!r})")
        self.psi2, self.scale = psi * psi, float(scale)
        self._w = 1.0 / (1.0 + self.psi2)

    def inner(self, ab: float, alpha: float, beta: float) -> float:
        """⟨(a, α), (b, β)⟩ from ab = aᵀb."""
        return self._w * (ab / self.scale**2 + self.psi2 * alpha * beta)

    def tangent_norm(self, tt: float) -> float:
        """‖(t, 1)‖ from tt = tᵀt: the length of the path's tangent per unit load."""
        return math.sqrt(self.inner(tt, 1.0, 1.0))

    def load_rate(self, tt: float, sign: int) -> float:
        """dλ/ds along the path where its tangent is sign·(t, 1): sign / ‖(t, 1)‖. Continuous
        through a limit point (where ‖t‖ → ∞ and the sign flips), so its zero locates one."""
        return sign / self.tangent_norm(tt)

    def roots(self, ww: float, wf: float, ff: float, dlam: float, ds: float) -> tuple[float, ...]:
        """The load corrections δλ with ‖(w + δλ δu_F, Δλ + δλ)‖ = ds, w = Δu + δu_R (the
        increment after the residual's correction), from ww = wᵀw, wf = wᵀδu_F, ff = δu_Fᵀδu_F.
        Empty when the sphere is missed (the step must be cut back)."""
        s2 = self.scale**2
        a = ff / s2 + self.psi2
        b = 2.0 * (wf / s2 + self.psi2 * dlam)
        c = ww / s2 + self.psi2 * dlam * dlam - (1.0 + self.psi2) * ds * ds
        if not (a > 0 and math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            return ()
        disc = b * b - 4.0 * a * c
        if disc < 0:
            if disc < -1e-12 * b * b:
                return ()
            disc = 0.0  # round-off on a tangential miss
        sq = math.sqrt(disc)
        q = -0.5 * (b + math.copysign(sq, b))  # the stable pair of roots
        if q == 0.0:
            return (0.0,)
        return (q / a, c / q)

    def choose(self, roots, uw: float, uf: float, dlam: float) -> float | None:
        """The root whose new increment (w + δλ δu_F, Δλ + δλ) is closest in direction to the
        increment so far (Δu, Δλ) (the largest inner product: both have the length ds), from
        uw = Δuᵀw, uf = Δuᵀδu_F: the one that goes on along the path instead of turning back."""
        if not roots:
            return None
        return max(roots, key=lambda r: self.inner(uw + r * uf, dlam + r, dlam))
