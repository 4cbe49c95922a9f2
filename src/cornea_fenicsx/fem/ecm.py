"""The Mooney–Rivlin ECM as UFL: energies and their closed-form first Piola–Kirchhoff stresses.

`law` is a `constitutive.MooneyRivlinMatrix` (or its copy with dolfinx Constants for floats,
`fem.forms.symbolic_parameters`). Ψ = K/4 (J² − 1 − 2 ln J) + s [μ1/2 (Ī1 − 3) + μ2/2 (Ī2 − 3)],
C̄ = J^−2/3 C, in MPa; the damage factor s = 1 − d scales μ1, μ2 but never K; `scale` may
be a pair (s1, s2) for μ1 and μ2 apart (cross-linking: damage times each treatment factor).
"""

from __future__ import annotations

import ufl


def volumetric_energy(law, J):
    """U(J) = K/4 (J² − 1 − 2 ln J) in MPa; J a UFL expression (or a positive float)."""
    return law.bulk_MPa / 4.0 * (J**2 - 1.0 - 2.0 * ufl.ln(J))


def isochoric_energy(law, F, scale=1.0):
    """s [μ1/2 (Ī1 − 3) + μ2/2 (Ī2 − 3)] in MPa, F the 3×3 deformation gradient (UFL)."""
    J = ufl.det(F)
    Cbar = J ** (-2.0 / 3.0) * F.T * F
    I1 = ufl.tr(Cbar)
    I2 = 0.5 * (I1**2 - ufl.tr(Cbar * Cbar))
    s1, s2 = _scales(scale)
    if s1 is s2:
        return s1 * (0.5 * law.mu1_MPa * (I1 - 3.0) + 0.5 * law.mu2_MPa * (I2 - 3.0))
    return 0.5 * s1 * law.mu1_MPa * (I1 - 3.0) + 0.5 * s2 * law.mu2_MPa * (I2 - 3.0)


def _scales(scale):
    """(s1, s2) scaling μ1 and μ2: one factor for both (damage), or a pair (cross-linking
    stiffens μ1 and μ2 by their own factors)."""
    if isinstance(scale, tuple):
        return scale
    return scale, scale


def strain_energy(law, F, scale=1.0):
    """Ψ(F) = U(det F) + isochoric part scaled by `scale` (float or UFL expression)."""
    return volumetric_energy(law, ufl.det(F)) + isochoric_energy(law, F, scale)


# First Piola–Kirchhoff stresses ∂Ψ/∂F in closed form. They equal ufl.derivative of the
# energies (to round-off; tests/fem/test_materials.py) but FFCx turns them into kernels about
# half as long as the automatic derivative: the residual is evaluated at every DR iteration.
def volumetric_stress(law, F):
    """∂U/∂F = K/2 (J² − 1) F^−T in MPa."""
    J = ufl.det(F)
    return law.bulk_MPa / 2.0 * (J**2 - 1.0) * ufl.inv(F).T


def isochoric_stress(law, F, scale=1.0):
    """∂/∂F of `isochoric_energy`: with Ī1 = J^−2/3 I1, Ī2 = J^−4/3 I2, ∂I1/∂F = 2F,
    ∂I2/∂F = 2(I1 F − F C), ∂J/∂F = J F^−T,
    s [μ1 J^−2/3 (F − I1/3 F^−T) + μ2 J^−4/3 (I1 F − F C − 2/3 I2 F^−T)] in MPa."""
    J = ufl.det(F)
    C = F.T * F
    I1 = ufl.tr(C)
    I2 = 0.5 * (I1**2 - ufl.tr(C * C))
    FinvT = ufl.inv(F).T
    Jm23 = J ** (-2.0 / 3.0)
    s1, s2 = _scales(scale)
    if s1 is s2:
        return s1 * (law.mu1_MPa * Jm23 * (F - I1 / 3.0 * FinvT)
                     + law.mu2_MPa * Jm23**2 * (I1 * F - F * C - 2.0 / 3.0 * I2 * FinvT))
    return (s1 * law.mu1_MPa * Jm23 * (F - I1 / 3.0 * FinvT)
            + s2 * law.mu2_MPa * Jm23**2 * (I1 * F - F * C - 2.0 / 3.0 * I2 * FinvT))
