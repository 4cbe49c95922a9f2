"""Vectorised two-node truss element (MODEL.md §5, paper App. A), pure numpy.

A truss joins nodes a and b with reference length L (mm) and reference area A (mm²); its
stretch is λ = l/L, l = |x_b − x_a|, its energy A L ψ(λ) (mJ). With n = (x_b − x_a)/l:

    T_b = P A n = −T_a                           (N, the internal force on node b)
    K_aa = K_bb = (α − β) n⊗n + β I,  K_ab = K_ba = −K_aa,  α = 𝒜 A/L,  β = P A/l   (N/mm)

All functions work on n trusses at once (arrays (n, 3) of positions, (n,) of L and A) with no
Python loop, since a cornea has ~10⁶ of them. Energies are rank-local sums: the caller reduces.
Zero-length trusses give non-finite values (numpy warns); the solver's checks catch them.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

LawFn = Callable[[np.ndarray], np.ndarray]
_BLOCK_SIGNS = np.array([[1.0, -1.0], [-1.0, 1.0]])


class TrussResponse(NamedTuple):
    """Per-truss results. T_a = −T_b; K is None when the tangent was not requested."""

    T_b: np.ndarray  # (n, 3) internal force on node b, N
    K: np.ndarray | None  # (n, 6, 6) tangent, dofs (a_x, a_y, a_z, b_x, b_y, b_z), N/mm
    stretch: np.ndarray  # (n,) λ = l/L
    force: np.ndarray  # (n,) axial force P A, N (positive in tension)


def truss_state(xa, xb, L) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Current length l (n,), unit direction n (n, 3) from a to b, and stretch λ = l/L (n,)."""
    return _edge_state(np.asarray(xb, dtype=float) - np.asarray(xa, dtype=float), L)


def _edge_state(d, L) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`truss_state` of the edge vectors d = x_b − x_a (n, 3)."""
    l = np.sqrt(np.einsum("ij,ij->i", d, d))
    return l, d / l[:, None], l / np.asarray(L, dtype=float)


def truss_forces_and_tangents(
    xa, xb, L, A, P_of_lam: LawFn, A_of_lam: LawFn | None = None, want_tangent: bool = True
) -> TrussResponse:
    """Internal forces and (optionally) 6×6 tangents of n trusses.

    P_of_lam, A_of_lam map stretches (n,) to P, 𝒜 (n,) in MPa, e.g. `Collagen().stress`,
    `Collagen().stiffness`. Per-truss damage 1 − d or symmetry-plane halving is passed by
    scaling A, since P and 𝒜 are linear in k1 / ε.
    """
    d = np.asarray(xb, dtype=float) - np.asarray(xa, dtype=float)
    return truss_response(d, L, A, P_of_lam, A_of_lam, want_tangent)


def truss_response(d, L, A, P_of_lam: LawFn, A_of_lam: LawFn | None = None,
                   want_tangent: bool = True) -> TrussResponse:
    """`truss_forces_and_tangents` of the trusses' current edge vectors d = x_b − x_a (n, 3)."""
    A = np.asarray(A, dtype=float)
    L = np.asarray(L, dtype=float)
    l, n, lam = _edge_state(d, L)
    force = P_of_lam(lam) * A
    T_b = force[:, None] * n
    K = None
    if want_tangent:
        if A_of_lam is None:
            raise ValueError("A_of_lam is required when want_tangent=True")
        beta = force / l
        alpha = A_of_lam(lam) * A / L
        Kaa = np.einsum("ij,ik->ijk", (alpha - beta)[:, None] * n, n)
        idx = np.arange(3)
        Kaa[:, idx, idx] += beta[:, None]
        # K[:, 3I+i, 3J+j] = S[I, J] Kaa[:, i, j]: one pass, faster than four block copies
        K = np.einsum("IJ,nij->nIiJj", _BLOCK_SIGNS, Kaa).reshape(-1, 6, 6)
    return TrussResponse(T_b=T_b, K=K, stretch=lam, force=force)


def truss_energy(xa, xb, L, A, psi_of_lam: LawFn) -> float:
    """Σ A L ψ(λ) over the given trusses (mJ = N·mm), rank-local."""
    L = np.asarray(L, dtype=float)
    _, _, lam = truss_state(xa, xb, L)
    return float(np.sum(np.asarray(A, dtype=float) * L * psi_of_lam(lam)))
