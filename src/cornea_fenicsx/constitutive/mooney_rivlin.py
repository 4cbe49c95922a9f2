"""Decoupled compressible Mooney–Rivlin extracellular matrix (ECM; MODEL.md §4, paper Eq. MR).

Its parameters, and its energy and principal stress in principal stretches (numpy: the
analytic references and the unit cell). The same energy as a UFL form of F is `fem/ecm.py`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..validation import real_field, require


@dataclass(frozen=True)
class MooneyRivlinMatrix:
    """Decoupled compressible Mooney–Rivlin extracellular matrix, parameters (its UFL energy: fem/ecm.py).

    Ψ = K/4 (J² − 1 − 2 ln J) + s [μ1/2 (Ī1 − 3) + μ2/2 (Ī2 − 3)], C̄ = J^−2/3 C, in MPa.
    mu2_MPa may be negative (paper: −0.0014) but the small-strain shear modulus μ1 + μ2 must be
    ≥ 0. The damage factor s = 1 − d scales μ1, μ2 but never K (damage does not remove volume
    stiffness). The split is exposed for a mean-dilatation (F-bar) element.
    """

    mu1_MPa: float = 0.0015
    mu2_MPa: float = -0.0014
    bulk_MPa: float = 5.0

    def __post_init__(self):
        mu1 = real_field(self, "mu1_MPa")
        mu2 = real_field(self, "mu2_MPa")
        require(real_field(self, "bulk_MPa") > 0, "bulk_MPa", "must be > 0")
        require(mu1 + mu2 >= 0, "mu2_MPa", "mu1_MPa + mu2_MPa (initial shear modulus) must be >= 0")


def mr_energy(l1, l2, l3, mu1, mu2, K):
    """W = K/4 (J^2 - 1 - 2 ln J) + mu1/2 (I1bar - 3) + mu2/2 (I2bar - 3) (MPa)."""
    J = l1 * l2 * l3
    I1 = l1**2 + l2**2 + l3**2
    I2 = (l1 * l2) ** 2 + (l2 * l3) ** 2 + (l3 * l1) ** 2
    return (K / 4 * (J**2 - 1 - 2 * np.log(J)) + mu1 / 2 * (J ** (-2 / 3) * I1 - 3)
            + mu2 / 2 * (J ** (-4 / 3) * I2 - 3))


def mr_principal_stress(l1, l2, l3, mu1, mu2, K):
    """Nominal principal stress W_1 = dW/dl1 (MPa); the others follow by permuting arguments.
    Works for complex arguments (complex-step derivatives)."""
    J = l1 * l2 * l3
    I1 = l1**2 + l2**2 + l3**2
    I2 = (l1 * l2) ** 2 + (l2 * l3) ** 2 + (l3 * l1) ** 2
    j23, j43 = J ** (-2 / 3), J ** (-4 / 3)
    return (K / 2 * (J**2 - 1) / l1
            + mu1 * j23 * (l1 - I1 / (3 * l1))
            + mu2 * j43 * (l1 * (l2**2 + l3**2) - 2 * I2 / (3 * l1)))
