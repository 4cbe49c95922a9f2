"""Exponential collagen fibril law of the trusses (MODEL.md §4, paper Eq. Coll, Table 2).

Units: MPa; one-dimensional in the stretch λ = l/L: `energy` ψ per reference volume, `stress`
the first Piola–Kirchhoff P = dψ/dλ, `stiffness` 𝒜 = dP/dλ, on scalars or numpy arrays.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..validation import real_field, require, require_bool


@dataclass(frozen=True)
class Collagen:
    """Exponential collagen fibre law ψ = k1/(2k2) [exp(k2(λ−1)²) − 1].

    k1_MPa: stiffness at λ = 1 (𝒜(1) = k1), ≥ 0.  k2: dimensionless exponential rate, ≥ 0
    (k2 = 0 is the linear limit ψ = k1/2 (λ−1)²).  The paper applies the law in tension and
    compression (default); `tension_only=True` gives ψ = P = 𝒜 = 0 for λ < 1 (buckling fibres).
    With k2 = 4000, exp overflows to inf for |λ−1| ≳ 0.42: a solver must treat that as failure.
    """

    k1_MPa: float = 1.8
    k2: float = 4000.0
    tension_only: bool = False

    def __post_init__(self):
        require(real_field(self, "k1_MPa") >= 0, "k1_MPa", "must be >= 0")
        require(real_field(self, "k2") >= 0, "k2", "must be >= 0")
        require_bool(self.tension_only, "tension_only")

    def _mask(self, lam: np.ndarray, values: np.ndarray) -> np.ndarray:
        return np.where(lam < 1.0, 0.0, values) if self.tension_only else values

    def energy(self, lam) -> np.ndarray:
        """ψ(λ) in MPa (energy per reference volume); expm1 keeps it accurate near λ = 1."""
        lam = np.asarray(lam, dtype=float)
        s2 = (lam - 1.0) ** 2
        if self.k2 == 0.0:
            psi = 0.5 * self.k1_MPa * s2
        else:
            psi = self.k1_MPa / (2.0 * self.k2) * np.expm1(self.k2 * s2)
        return self._mask(lam, psi)

    def stress(self, lam) -> np.ndarray:
        """P(λ) = k1 (λ−1) exp(k2(λ−1)²) in MPa."""
        lam = np.asarray(lam, dtype=float)
        s = lam - 1.0
        return self._mask(lam, self.k1_MPa * s * np.exp(self.k2 * s * s))

    def stiffness(self, lam) -> np.ndarray:
        """𝒜(λ) = k1 [1 + 2k2(λ−1)²] exp(k2(λ−1)²) in MPa."""
        lam = np.asarray(lam, dtype=float)
        s2 = (lam - 1.0) ** 2
        return self._mask(lam, self.k1_MPa * (1.0 + 2.0 * self.k2 * s2) * np.exp(self.k2 * s2))

    def scaled(self, factor: float) -> "Collagen":
        """The law with k1 multiplied by `factor` (damage 1−d); P, ψ, 𝒜 scale linearly."""
        return dataclasses.replace(self, k1_MPa=self.k1_MPa * factor)
