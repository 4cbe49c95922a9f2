"""Lennard-Jones proteoglycan crosslink law of the trusses (MODEL.md §4, paper Eq. PG, Table 2).

Units: MPa; one-dimensional in the stretch λ = l/L, on scalars or numpy arrays.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..validation import real_field, require


@dataclass(frozen=True)
class Crosslink:
    """Lennard-Jones proteoglycan crosslink ψ = ε λ^−a (λ^−a − 2), normalised so ψ(1) = −ε.

    epsilon_MPa: well depth, ≥ 0.  a: dimensionless exponent, > 0.  The force P peaks at
    `peak_stretch` and softens beyond it (𝒜 < 0): a material instability.
    """

    epsilon_MPa: float = 0.01
    a: float = 6.0

    def __post_init__(self):
        require(real_field(self, "epsilon_MPa") >= 0, "epsilon_MPa", "must be >= 0")
        require(real_field(self, "a") > 0, "a", "must be > 0")

    def energy(self, lam) -> np.ndarray:
        """ψ(λ) = ε λ^−a (λ^−a − 2) in MPa."""
        r = np.asarray(lam, dtype=float) ** -self.a
        return self.epsilon_MPa * r * (r - 2.0)

    def stress(self, lam) -> np.ndarray:
        """P(λ) = 2aε λ^−(a+1) (1 − λ^−a) in MPa; zero at λ = 1."""
        inverse = 1.0 / np.asarray(lam, dtype=float)
        r = _power(inverse, self.a)
        return 2.0 * self.a * self.epsilon_MPa * r * inverse * (1.0 - r)

    def stiffness(self, lam) -> np.ndarray:
        """Exact 𝒜 = dP/dλ = 2aε λ^−(2a+2) [(2a+1) − (a+1) λ^a] in MPa.

        Not the paper's printed Eq. (PG_Stiff); see `paper_printed_crosslink_stiffness`.
        """
        lam = np.asarray(lam, dtype=float)
        a = self.a
        return 2.0 * a * self.epsilon_MPa * lam ** (-(2.0 * a + 2.0)) * (
            (2.0 * a + 1.0) - (a + 1.0) * lam**a
        )

    @property
    def peak_stretch(self) -> float:
        """Stretch of maximum force, ((2a+1)/(a+1))^(1/a) (≈ 1.1087 for a = 6); 𝒜 = 0 there."""
        return ((2.0 * self.a + 1.0) / (self.a + 1.0)) ** (1.0 / self.a)

    def scaled(self, factor: float) -> "Crosslink":
        """The law with ε multiplied by `factor` (damage 1−d)."""
        return dataclasses.replace(self, epsilon_MPa=self.epsilon_MPa * factor)


def _power(x: np.ndarray, exponent: float) -> np.ndarray:
    """x**exponent; by repeated squaring when the exponent is a small whole number (a = 6: three
    multiplications instead of pow, the largest cost of the truss residual that dynamic
    relaxation evaluates every iteration)."""
    n = int(exponent)
    if n != exponent or not 1 <= n <= 64:
        return x**exponent
    result, square = None, x
    while n:
        if n & 1:
            result = square.copy() if result is None else result * square
        n >>= 1
        if n:
            square = square * square
    return result


def paper_printed_crosslink_stiffness(lam, epsilon: float, a: float) -> np.ndarray:
    """The paper's Eq. (PG_Stiff), 2εa λ^−2(a+1) [2(a+1) − λ^a (2+a)], kept only to document it.

    It is NOT dP/dλ of the paper's own Eq. (PG_Sig): it agrees with the exact tangent
    (2a²ε) at λ = 1 only. Never use it in a solver.
    """
    lam = np.asarray(lam, dtype=float)
    return 2.0 * epsilon * a * lam ** (-2.0 * (a + 1.0)) * (2.0 * (a + 1.0) - lam**a * (2.0 + a))
