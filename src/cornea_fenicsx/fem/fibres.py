"""The variance-based continuum model in dolfinx: its fibre energy in UFL and, per cell, the mean
collagen directions and dispersion it is evaluated with.

The two fibril families follow the same grid lines as the collagen trusses: family 1 along
grid direction i (NT at the centre, turning circumferential/radial towards the limbus) and
family 2 along j. Per cell, a_i is the mean of the cell's four i-edges (reference
configuration), normalised; likewise a_j. The dispersion kappa and <cos^4> come from the von
Mises concentration b(r) at the cell centroid's in-plane radius.
"""

from __future__ import annotations

import numpy as np

import ufl

from ..constitutive.variance_based import (ConcentrationProfile, per_family,
                                           validate_if_number)
from ..errors import InputError


def cell_directions(nodes_ijs: np.ndarray, nodes_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit mean i- and j-edge directions of cells given their 8 nodes' grid indices (c, 8, 3)
    and coordinates (c, 8, 3), in any corner order."""
    out = []
    for axis in (0, 1):
        idx = nodes_ijs[:, :, axis]
        hi = idx == idx.max(axis=1, keepdims=True)
        d = (np.where(hi[..., None], nodes_x, 0).sum(1) - np.where(~hi[..., None], nodes_x, 0).sum(1)) / 4
        out.append(d / np.linalg.norm(d, axis=1, keepdims=True))
    return out[0], out[1]


def cell_dispersion(centroids: np.ndarray, profile: ConcentrationProfile):
    """(kappa, <cos^4>) per cell from b at the centroid's in-plane radius."""
    _, c2, c4 = profile.moments_at(np.hypot(centroids[:, 0], centroids[:, 1]))
    return 0.5 * (1.0 - c2), c4


def dg0_fields(cornea_mesh, profile: ConcentrationProfile):
    """DG0 dolfinx Functions a1, a2 (vectors), kappa and mean_cos4 on every local cell."""
    import dolfinx

    msh = cornea_mesh.mesh
    geom = msh.geometry.dofmaps[0]
    ijs = cornea_mesh.grid.node_ijs[cornea_mesh.node_grid_index[geom]]
    x = msh.geometry.x[geom]
    a1, a2 = cell_directions(ijs, x)
    kappa, c4 = cell_dispersion(x.mean(axis=1), profile)
    Vv = dolfinx.fem.functionspace(msh, ("DG", 0, (3,)))
    Vs = dolfinx.fem.functionspace(msh, ("DG", 0))
    fields = {}
    for name, values, space in (("a1", a1, Vv), ("a2", a2, Vv), ("kappa", kappa, Vs), ("mean_cos4", c4, Vs)):
        f = dolfinx.fem.Function(space, name=name)
        bs = space.dofmap.index_map_bs
        f.x.array.reshape(-1, bs)[space.dofmap.list[:, 0]] = np.reshape(values, (-1, bs))
        fields[name] = f
    return fields


def ufl_pseudo_invariants(Cbar, a0, kappa, mean_cos4):
    """(Ī4* − 1, σ²) as UFL expressions, from closed-form contractions with D = C̄ − I."""
    D = Cbar - ufl.Identity(3)
    Da = D * a0
    d4 = ufl.dot(a0, Da)
    d5 = ufl.dot(Da, Da)
    trD = ufl.tr(D)
    alpha = 0.375 * (mean_cos4 + 4.0 * kappa - 1.0)
    beta = 3.75 * (1.0 - mean_cos4) - 9.0 * kappa
    gamma = 4.375 * mean_cos4 + 7.5 * kappa - 3.375
    e = kappa * trD + (1.0 - 3.0 * kappa) * d4  # H : D = Ī4* − 1
    m4 = (
        alpha / 3.0 * (trD**2 + 2.0 * ufl.inner(D, D))
        + beta / 3.0 * (trD * d4 + 2.0 * d5)
        + gamma * d4**2
    )
    return e, m4 - e**2


def strain_energy(fibres, F, a0_list, kappa, mean_cos4, scale=1.0):
    """Ψ_aniso(F) in MPa of the `VarianceBasedFibres` law `fibres` as a UFL expression.

    F: 3×3 deformation gradient (UFL; may be a ufl.variable). a0_list: sequence of unit
    reference mean directions (UFL 3-vectors), one per family. kappa, mean_cos4: the
    dispersion κ and ⟨cos⁴Θ⟩ (floats or UFL scalars, e.g. DG0/quadrature functions), one
    value for all families or a sequence with one per family; they must be a consistent
    pair (e.g. from `von_mises_moments`). scale: damage factor 1 − d multiplying k1.
    """
    if isinstance(a0_list, (str, bytes)) or len(a0_list) == 0:
        raise InputError("a0_list", "a non-empty sequence of unit 3-vectors")
    n = len(a0_list)
    kappas = per_family(kappa, n, "kappa")
    c4s = per_family(mean_cos4, n, "mean_cos4")
    J = ufl.det(F)
    Cbar = J ** (-2.0 / 3.0) * F.T * F
    total = 0
    for a0, k, c4 in zip(a0_list, kappas, c4s):
        validate_if_number(k, c4)
        e, sigma2 = ufl_pseudo_invariants(Cbar, a0, k, c4)
        total = total + fibres.family_energy(e, sigma2, scale, ufl.exp)
    return total
