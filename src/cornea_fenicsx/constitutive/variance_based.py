"""Variance-based (VB) fibre model of Pandolfi & Vasta 2012 (MODEL.md §7, paper App. B).

Two families M = 1, 2 of collagen fibrils, each dispersed about a mean reference direction
a0_M with a rotationally symmetric density ρ(Θ), Θ the angle between a fibril a and a0.
The exponential fibre law is averaged over the dispersion to second order in the variance of
the fourth pseudo-invariant I4(a) = a·C̄a (C̄ = J^−2/3 FᵀF, isochoric):

    Ψ_aniso = Σ_M s k1/(2k2) exp[k2(Ī4*_M − 1)²] (1 + K*(Ī4*_M) σ²_M)            (MPa)
    Ī4*_M = ⟨I4⟩ = H_M : C̄,   H_M = ⟨a⊗a⟩ = κ I + (1 − 3κ) A0,   A0 = a0⊗a0,
    σ²_M = ⟨I4²⟩ − ⟨I4⟩² = C̄ : ⟨a⊗a⊗a⊗a⟩ : C̄ − (H_M : C̄)²,
    K*(Ī4*) = k2 + 2k2²(Ī4* − 1)²,

with s a damage factor (1 − d) multiplying k1 (MODEL.md §7). ⟨·⟩ = (1/4π)∫_S² ρ(a) · dω with
ρ normalised to (1/4π)∫ρ dω = 1; κ = ¼∫_0^π ρ sin³Θ dΘ = ½⟨sin²Θ⟩ = (1 − ⟨cos²Θ⟩)/2 (the
Gasser–Ogden–Holzapfel convention): κ = 1/3 is isotropic, κ = 0 perfect alignment.

Form choices, read from the paper's Appendix B (which MODEL.md §7 copies verbatim):
- No "− 1": the paper writes k1/(2k2) exp[·](1 + K*σ²), not k1/(2k2){exp[·](1 + K*σ²) − 1}.
  The two differ by the constant k1/(2k2) per family (≈ 3.9e-4 MPa for Table 2), so stress and
  tangent are identical. The paper's form is the default; `zero_at_identity=True` subtracts
  the constant so that Ψ_aniso(I) = 0 (useful for energy outputs only).
- The expression is the second-order expansion ⟨ψ(I4)⟩ ≈ ψ(⟨I4⟩) + ½ψ''(⟨I4⟩)σ² of
  ψ(I4) = k1/(2k2)[exp(k2(I4 − 1)²) − 1]: ½ψ'' = k1/(2k2) exp(k2(I4−1)²) K*(I4), hence K*.
- Fibres act in tension and compression: Appendix B has no tension-only switch (nor does
  MODEL.md), so none is offered here.
- The paper does not give κ(x) (Table 2: "location dependant"); MODEL.md makes it a parameter
  field, by default from a von Mises concentration b(r) — `ConcentrationProfile`.
- Both families share k1, k2 and κ (Table 2: "both families").
The mean directions a0_M must be unit vectors (not re-normalised in UFL).

Fourth moment of a rotationally symmetric density (derivation)
-----------------------------------------------------------------
Symmetrisations, normalised so that Sym(X) = X for a fully symmetric X:
  Sym(I⊗I)_ijkl  = (δij δkl + δik δjl + δil δjk)/3,
  Sym(I⊗A0)_ijkl = (δij Akl + δkl Aij + δik Ajl + δjl Aik + δil Ajk + δjk Ail)/6,
  A0⊗A0 = a0⊗a0⊗a0⊗a0 (already fully symmetric).
M = ⟨a⊗a⊗a⊗a⟩ is fully symmetric and invariant under rotations about a0, so (the general such
tensor) M = α Sym(I⊗I) + β Sym(I⊗A0) + γ A0⊗A0. Take a0 = e3, a = (sinΘ cosφ, sinΘ sinφ, cosΘ),
φ uniform and independent of Θ (⟨cos⁴φ⟩ = 3/8, ⟨cos²φ sin²φ⟩ = 1/8, ⟨cos²φ⟩ = 1/2), and write
c2 = ⟨cos²Θ⟩, c4 = ⟨cos⁴Θ⟩, so ⟨sin⁴Θ⟩ = 1 − 2c2 + c4 and ⟨sin²Θ cos²Θ⟩ = c2 − c4:
  M_1111 = ⟨sin⁴Θ⟩ 3/8               = α
  M_1122 = ⟨sin⁴Θ⟩ 1/8               = α/3            (consistent with M_1111)
  M_1133 = ⟨sin²Θ cos²Θ⟩ 1/2         = α/3 + β/6
  M_3333 = c4                        = α + β + γ
whence
  α = 3/8 (1 − 2c2 + c4),
  β = −3/4 + 9/2 c2 − 15/4 c4,
  γ = 3/8 − 15/4 c2 + 35/8 c4         (= ⟨P4(cosΘ)⟩, the 4th Legendre moment),
or with c2 = 1 − 2κ:  α = 3/8 (c4 + 4κ − 1),  β = 15/4 (1 − c4) − 9κ,  γ = 35/8 c4 + 15/2 κ − 27/8.
Checks: isotropy (c2, c4) = (1/3, 1/5) gives α = 1/5, β = γ = 0, i.e. M_ijkl = (δδ+δδ+δδ)/15;
alignment (1, 1) gives α = β = 0, γ = 1.  Contracting a pair, M_ijkk = (5α/3 + β/6) δij +
(7β/6 + γ) A0_ij = κ δij + (1 − 3κ) A0_ij = H_ij.

Contractions with a symmetric tensor X (so no rank-4 tensor is built in UFL):
  X : Sym(I⊗I) : X  = [(tr X)² + 2 tr(X²)]/3,
  X : Sym(I⊗A0) : X = [tr X (a0·X a0) + 2 |X a0|²]/3,
  X : A0⊗A0 : X     = (a0·X a0)².
Because ⟨a·a⟩ = 1, I4(a) − 1 = a·D a with D = C̄ − I, and the variance is shift-invariant:
σ² = D : M : D − (H : D)² and Ī4* − 1 = H : D. This form is used in UFL: it has no
cancellation of O(1) terms near the reference state (σ² = O(|D|²)). It is algebraically the
same as C̄ : M : C̄ − (H : C̄)² only because M's closed form contracts exactly to H (c2 = 1−2κ).

von Mises density (π-periodic, 3D): ρ(Θ) ∝ exp(b (cos 2Θ + 1)) = exp(2b cos²Θ), b ≥ 0.
With x = |cosΘ|, ⟨f(cosΘ)⟩ = ∫_0^1 f(x) e^{2b(x² − 1)} dx / ∫_0^1 e^{2b(x² − 1)} dx for even f.
The weight is concentrated in 1 − x ≲ 1/(4b), so the integral is taken in s = 1 − x by
composite Gauss–Legendre on panels graded with the scale 1/(1 + 4b) (accurate to round-off for
all b ≥ 0). b = 0: κ = 1/3 (isotropy); b → ∞: κ ≈ 1/(4b) → 0. Integration by parts gives
c4 = c2 − (3c2 − 1)/(4b) (b > 0), a check independent of the quadrature.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import is_number, real_field, require, require_bool, require_number

# --- fourth moment (numpy) ------------------------------------------------------------------

_TOL = 1e-9


def fourth_moment_coefficients(mean_cos2, mean_cos4):
    """(α, β, γ) of ⟨a⊗a⊗a⊗a⟩ = α Sym(I⊗I) + β Sym(I⊗A0) + γ A0⊗A0 (see module docstring).

    Works with floats, numpy arrays or UFL expressions alike (no validation).
    """
    c2, c4 = mean_cos2, mean_cos4
    alpha = 0.375 * (1.0 - 2.0 * c2 + c4)
    beta = -0.75 + 4.5 * c2 - 3.75 * c4
    gamma = 0.375 - 3.75 * c2 + 4.375 * c4
    return alpha, beta, gamma


def _unit_vector(a0, field: str = "a0") -> np.ndarray:
    a = np.asarray(a0, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or abs(np.linalg.norm(a) - 1.0) > 1e-8:
        raise InputError(field, f"a unit 3-vector (got {a0!r})")
    return a


def _check_moments(mean_cos2, mean_cos4):
    """Realisability of (⟨cos²⟩, ⟨cos⁴⟩): 0 ≤ c2 ≤ 1 and c2² ≤ c4 ≤ c2 (Cauchy–Schwarz)."""
    c2 = float(mean_cos2)
    c4 = float(mean_cos4)
    require_number(c2, "mean_cos2", f"in [0, 1] (got {mean_cos2!r})", -_TOL, 1.0 + _TOL)
    require_number(c4, "mean_cos4", f"in [mean_cos2², mean_cos2] = [{c2 * c2:g}, {c2:g}] (got {mean_cos4!r})",
                   c2 * c2 - _TOL, c2 + _TOL)
    return c2, c4


def _check_kappa(kappa) -> float:
    """κ as a float in [0, 1/3] (to round-off), else InputError."""
    k = float(kappa)
    return require_number(k, "kappa", f"in [0, 1/3] (got {kappa!r})", -_TOL, 1.0 / 3.0 + _TOL)


def second_moment(a0, kappa) -> np.ndarray:
    """H = ⟨a⊗a⟩ = κ I + (1 − 3κ) a0⊗a0, shape (3, 3)."""
    a = _unit_vector(a0)
    k = _check_kappa(kappa)
    return k * np.eye(3) + (1.0 - 3.0 * k) * np.outer(a, a)


def fourth_moment(a0, mean_cos2, mean_cos4) -> np.ndarray:
    """⟨a⊗a⊗a⊗a⟩ (shape (3,3,3,3)) of a rotationally symmetric density about unit a0."""
    a = _unit_vector(a0)
    c2, c4 = _check_moments(mean_cos2, mean_cos4)
    alpha, beta, gamma = fourth_moment_coefficients(c2, c4)
    d = np.eye(3)
    A = np.outer(a, a)
    e = np.einsum
    sym_ii = (e("ij,kl->ijkl", d, d) + e("ik,jl->ijkl", d, d) + e("il,jk->ijkl", d, d)) / 3.0
    sym_ia = (
        e("ij,kl->ijkl", d, A) + e("ij,kl->ijkl", A, d) + e("ik,jl->ijkl", d, A)
        + e("ik,jl->ijkl", A, d) + e("il,jk->ijkl", d, A) + e("il,jk->ijkl", A, d)
    ) / 6.0
    return alpha * sym_ii + beta * sym_ia + gamma * e("i,j,k,l->ijkl", a, a, a, a)


# --- von Mises moments (numpy quadrature) ----------------------------------------------------

_GL_POINTS = 40
_GL_X, _GL_W = np.polynomial.legendre.leggauss(_GL_POINTS)
# panel breakpoints in s = 1 − |cosΘ|, in units of the concentration scale 1/(1 + 4b)
_PANELS = np.array([0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0])


def _check_b(b) -> np.ndarray:
    arr = np.asarray(b, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise InputError("b", f"finite and >= 0 (got {b!r})")
    return arr


def von_mises_moments(b):
    """(κ, ⟨cos²Θ⟩, ⟨cos⁴Θ⟩) of ρ ∝ exp(b(cos 2Θ + 1)) on the unit sphere; vectorised over b.

    b ≥ 0 (scalar or array, any shape); the three results have b's shape. κ = (1 − ⟨cos²Θ⟩)/2.
    """
    barr = _check_b(b)
    bf = barr.reshape(-1, 1, 1)                       # (n, 1, 1)
    tau = 1.0 / (1.0 + 4.0 * bf)                       # (n, 1, 1)
    edges = np.minimum(np.append(_PANELS, np.inf)[None, :, None] * tau, 1.0)
    edges[:, -1, :] = 1.0                              # last panel reaches s = 1
    lo, hi = edges[:, :-1, :], edges[:, 1:, :]         # (n, p, 1)
    half = 0.5 * (hi - lo)
    s = lo + half * (_GL_X[None, None, :] + 1.0)       # (n, p, q)
    w = half * _GL_W[None, None, :] * np.exp(-2.0 * bf * s * (2.0 - s))  # = exp(2b(x²−1))
    x2 = (1.0 - s) ** 2
    norm = w.sum(axis=(1, 2))
    c2 = (w * x2).sum(axis=(1, 2)) / norm
    c4 = (w * x2 * x2).sum(axis=(1, 2)) / norm
    shape = barr.shape
    c2 = c2.reshape(shape)
    c4 = c4.reshape(shape)
    kappa = 0.5 * (1.0 - c2)
    if shape == ():
        return float(kappa), float(c2), float(c4)
    return kappa, c2, c4


def b_from_kappa(kappa):
    """The concentration b ≥ 0 with κ(b) = kappa ∈ (0, 1/3]; vectorised (bisection in log b)."""
    k = np.asarray(kappa, dtype=float)
    if not np.all(np.isfinite(k)) or np.any(k <= 0.0) or np.any(k > 1.0 / 3.0):
        raise InputError("kappa", f"in (0, 1/3] (got {kappa!r})")
    lo = np.full(k.shape, -30.0)  # log b; κ(e^-30) = 1/3 to round-off
    hi = np.full(k.shape, 40.0)
    for _ in range(120):
        mid = 0.5 * (lo + hi)
        km = von_mises_moments(np.exp(mid))[0]
        above = km > k  # κ decreases with b: need larger b
        lo = np.where(above, mid, lo)
        hi = np.where(above, hi, mid)
    b = np.exp(0.5 * (lo + hi))
    b = np.where(k >= 1.0 / 3.0 - 1e-15, 0.0, b)
    return float(b) if b.shape == () else b


# --- the VB fibre energy ---------------------------------------------------------------------


def per_family(value, n: int, field: str) -> list:
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            raise InputError(field, f"one value or one per family ({n}), got {len(value)}")
        return list(value)
    return [value] * n


def validate_if_number(kappa, mean_cos4):
    if is_number(kappa):
        k = _check_kappa(kappa)
        if is_number(mean_cos4):
            _check_moments(1.0 - 2.0 * k, mean_cos4)


def pseudo_invariants_numpy(Cbar, a0, kappa, mean_cos4):
    """(Ī4*, σ²) by explicit contraction with the rank-4 `fourth_moment` (an independent path)."""
    C = np.asarray(Cbar, dtype=float)
    k = float(kappa)
    H = second_moment(a0, k)
    M = fourth_moment(a0, 1.0 - 2.0 * k, mean_cos4)
    i4 = float(np.einsum("ij,ij->", H, C))
    sigma2 = float(np.einsum("ij,ijkl,kl->", C, M, C)) - i4 * i4
    return i4, sigma2


@dataclass(frozen=True)
class VarianceBasedFibres:
    """Two (or more) dispersed fibre families, Pandolfi & Vasta 2012 (module docstring).

    k1_MPa ≥ 0 (Table 2: 0.2), k2 > 0 (Table 2: 510; k2 = 0 is excluded because the paper's
    form has the constant k1/(2k2)). zero_at_identity: subtract k1/(2k2) per family (not the
    paper's form; changes neither stress nor tangent).
    """

    k1_MPa: float = 0.2
    k2: float = 510.0
    zero_at_identity: bool = False

    def __post_init__(self):
        require(real_field(self, "k1_MPa") >= 0, "k1_MPa", "must be >= 0")
        require(real_field(self, "k2") > 0, "k2", "must be > 0")
        require_bool(self.zero_at_identity, "zero_at_identity")

    def family_energy(self, e, sigma2, scale, exp):
        k1, k2 = self.k1_MPa, self.k2
        kstar = k2 + 2.0 * k2 * k2 * e * e
        psi = exp(k2 * e * e) * (1.0 + kstar * sigma2)
        if self.zero_at_identity:
            psi = psi - 1.0
        return scale * (k1 / (2.0 * k2)) * psi

    def energy_numpy(self, F, a0, kappa, mean_cos4, scale=1.0) -> float:
        """Ψ_aniso for one F (3×3 array) in MPa, via the explicit rank-4 moment (for tests).

        a0: one unit 3-vector or an (n, 3) array of them; kappa, mean_cos4 one value or one per
        family.
        """
        F = np.asarray(F, dtype=float)
        if F.shape != (3, 3) or not np.all(np.isfinite(F)) or np.linalg.det(F) <= 0:
            raise InputError("F", "a finite 3×3 array with det F > 0")
        dirs = np.atleast_2d(np.asarray(a0, dtype=float))
        n = dirs.shape[0]
        if dirs.ndim != 2 or dirs.shape[1] != 3:
            raise InputError("a0", "a unit 3-vector or an (n, 3) array of them")
        as_seq = lambda v: list(np.ravel(v)) if np.ndim(v) else float(v)  # noqa: E731
        kappas = per_family(as_seq(kappa), n, "kappa")
        c4s = per_family(as_seq(mean_cos4), n, "mean_cos4")
        Cbar = np.linalg.det(F) ** (-2.0 / 3.0) * F.T @ F
        total = 0.0
        for a, k, c4 in zip(dirs, kappas, c4s):
            i4, sigma2 = pseudo_invariants_numpy(Cbar, a, k, c4)
            total += self.family_energy(i4 - 1.0, sigma2, scale, np.exp)
        return float(total)

    def scaled(self, factor: float) -> "VarianceBasedFibres":
        """The law with k1 multiplied by `factor` (damage 1 − d)."""
        return dataclasses.replace(self, k1_MPa=self.k1_MPa * factor)


# --- spatial dispersion --------------------------------------------------------------------


@dataclass(frozen=True)
class ConcentrationProfile:
    """von Mises concentration b(r) = b_centre + (b_limbus − b_centre) min(r/R, 1), R = radius_mm.

    Linear in the in-plane distance r from the corneal apex (mm), constant b_limbus for r ≥ R
    (R = 5.3 mm, the limbus radius of Table 1). The paper gives no values (Table 2: κ "location
    dependant"). ASSUMPTION for the defaults: fibrils moderately dispersed at the centre,
    κ ≈ 0.15 (b = 1.97 gives κ = 0.1498), and well aligned at the limbus (the circumferential
    annulus of Aghamohammadzadeh 2004), κ ≈ 0.05 (b = 5.33 gives κ = 0.0500). These are not
    from Pandolfi & Vasta 2012; `from_kappa` sets κ directly.
    """

    b_centre: float = 1.97
    b_limbus: float = 5.33
    radius_mm: float = 5.3

    def __post_init__(self):
        require(real_field(self, "b_centre") >= 0, "b_centre", "must be >= 0")
        require(real_field(self, "b_limbus") >= 0, "b_limbus", "must be >= 0")
        require(real_field(self, "radius_mm") > 0, "radius_mm", "must be > 0")

    @classmethod
    def from_kappa(cls, kappa_centre: float, kappa_limbus: float, radius_mm: float = 5.3):
        """The profile whose end values have dispersion κ (each in (0, 1/3])."""
        out = []
        for name, k in (("kappa_centre", kappa_centre), ("kappa_limbus", kappa_limbus)):
            try:
                out.append(b_from_kappa(k))
            except InputError as err:
                raise InputError(name, err.allowed) from None
        return cls(float(out[0]), float(out[1]), radius_mm)

    def b_at(self, r_mm):
        """b at in-plane radius r_mm ≥ 0 (scalar or array; same shape)."""
        r = np.asarray(r_mm, dtype=float)
        if not np.all(np.isfinite(r)) or np.any(r < 0.0):
            raise InputError("r_mm", "finite and >= 0")
        t = np.minimum(r / self.radius_mm, 1.0)
        b = self.b_centre + (self.b_limbus - self.b_centre) * t
        return float(b) if b.shape == () else b

    def moments_at(self, r_mm):
        """(κ, ⟨cos²Θ⟩, ⟨cos⁴Θ⟩) at radius r_mm, for a DG0/quadrature field."""
        return von_mises_moments(self.b_at(r_mm))
