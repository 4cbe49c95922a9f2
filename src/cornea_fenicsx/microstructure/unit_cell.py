"""One unit cell under planar equibiaxial tension (paper §3.2, Fig. 4B), pure numpy.

The cell is an odd-layer unit cell (MODEL.md §3): a hexahedron of in-plane edge L_IP (x = i,
y = j) and height L_OP (z, anterior up), its ECM, and its 16 trusses (`CELL_PAIRS`, kinds
from `cell_truss_kinds` for layer k = 1: bottom face collagen along i, top face collagen
along j, crosslinks on the other edges, the face diagonals and the 4 body diagonals). The
shape factor is f = L_IP / L_OP; the lateral facet area L_IP L_OP is held fixed (paper: "the
referential cross-sectional area of the facets over which the force is applied is kept the
same", so the ECM's share of the force does not depend on f).

Loading. Planar equibiaxial tension as in a planar biaxial test: every node lies on an x and
a y lateral facet, so x and y of all 8 nodes are prescribed, x -> lambda x, y -> lambda y.
The thickness is either free (`thickness="free"`, default: zero net z-force on the top face,
the sheet thins as the nearly incompressible ECM requires) or held (`"fixed"`, lambda_z = 1,
plane strain in z). By the x- and y-mirror symmetry of the cell all top nodes move alike, so
the deformation is homogeneous, F = diag(lambda, lambda, lambda_z), and the ECM's nominal
stress is the analytic Mooney-Rivlin one (no finite elements needed: Q1 is exact for a
homogeneous F).

Force. The lateral facet force is the x-force on the 4 nodes of the x = L_IP facet:
F_x = P_xx L_IP L_OP (ECM) + the x-components of the internal forces of the trusses that end
on that facet. Only the body diagonals see L_OP: their stretch is
sqrt((2 lambda^2 f^2 + lambda_z^2) / (2 f^2 + 1)), near lambda for f >> 1 and near lambda_z < 1
(compression) for f << 1, which is why the cell softens as f decreases.

Truss areas (`areas`): "weighting" (default) applies paper Eq. (Weight) to a mesh of one cell,
N_M = N_L = 1: w_M = 1, face trusses (both nodes on the posterior or the anterior surface)
w_L = 1/2, body diagonals w_L = 1, times A-bar = 1 mm^2. "uniform": A = A-bar for every truss.
"""

from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np

from ..constitutive.materials import Materials
from ..constitutive.mooney_rivlin import mr_principal_stress
from .truss import truss_forces_and_tangents
from .trusswork import BODY_DIAGONALS, CELL_PAIRS, COLLAGEN, CROSSLINK, REFERENCE_AREA_MM2, cell_truss_kinds

BOTTOM, TOP = (0, 1, 2, 3), (4, 5, 6, 7)
X_PLUS = (1, 2, 5, 6)  # VTK corners on the facet x = L_IP
AREA_RULES = ("weighting", "uniform")
THICKNESS = ("free", "fixed")


@dataclass(frozen=True)
class UnitCell:
    """Reference geometry and trusses of one odd unit cell."""

    f: float
    L_ip: float
    L_op: float
    nodes: np.ndarray      # (8, 3) VTK corner order
    pairs: np.ndarray      # (16, 2)
    kind: np.ndarray       # (16,) COLLAGEN / CROSSLINK
    area: np.ndarray       # (16,) mm^2
    length: np.ndarray     # (16,) mm

    @property
    def facet_area(self) -> float:
        return self.L_ip * self.L_op

    @property
    def body_diagonal(self) -> np.ndarray:
        return np.isin(np.arange(16), [list(map(tuple, CELL_PAIRS)).index(p) for p in BODY_DIAGONALS])


def make_unit_cell(f: float, facet_area_mm2: float = 1.0, areas: str = "weighting") -> UnitCell:
    """The odd unit cell of shape factor f = L_IP / L_OP and lateral facet area L_IP L_OP."""
    if not f > 0 or not facet_area_mm2 > 0:
        raise ValueError("f and the facet area must be > 0")
    if areas not in AREA_RULES:
        raise ValueError(f"areas must be one of {AREA_RULES}")
    L_ip, L_op = np.sqrt(f * facet_area_mm2), np.sqrt(facet_area_mm2 / f)
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * L_ip
    nodes = np.vstack([np.c_[sq, np.zeros(4)], np.c_[sq, np.full(4, L_op)]])
    kind = cell_truss_kinds(types.SimpleNamespace(cell_ijk=np.array([[0, 0, 1]])))[0]  # layer 1: odd
    pairs = CELL_PAIRS.copy()
    if areas == "uniform":
        area = np.full(16, REFERENCE_AREA_MM2)
    else:  # N_M = N_L = 1: a truss within the bottom (s = 0) or top (s = N_L) face gets w_L = 1/2
        z = nodes[:, 2]
        on_face = z[pairs[:, 0]] == z[pairs[:, 1]]
        area = REFERENCE_AREA_MM2 * np.where(on_face, 0.5, 1.0)
    length = np.linalg.norm(nodes[pairs[:, 1]] - nodes[pairs[:, 0]], axis=1)
    return UnitCell(float(f), float(L_ip), float(L_op), nodes, pairs, kind, area, length)


@dataclass(frozen=True)
class EquibiaxialResponse:
    """Lateral facet force (N) against the in-plane stretch, split by constituent."""

    stretch: np.ndarray             # in-plane stretch lambda
    thickness_stretch: np.ndarray   # lambda_z
    force_N: np.ndarray             # total x-force on the x = L_IP facet
    ecm_N: np.ndarray
    collagen_N: np.ndarray
    crosslink_N: np.ndarray         # in-plane crosslinks (edges, face diagonals)
    body_diagonal_N: np.ndarray     # the 4 out-of-plane crosslinks
    body_diagonal_stretch: np.ndarray


def _truss_nodal_forces(cell: UnitCell, x: np.ndarray, materials: Materials, select=None):
    """Internal truss forces on the 8 nodes (8, 3) at deformed positions x (8, 3)."""
    sel = np.ones(16, bool) if select is None else select
    out = np.zeros((8, 3))
    for k, law in ((COLLAGEN, materials.collagen), (CROSSLINK, materials.crosslink)):
        m = sel & (cell.kind == k)
        if not m.any():
            continue
        a, b = cell.pairs[m, 0], cell.pairs[m, 1]
        res = truss_forces_and_tangents(x[a], x[b], cell.length[m], cell.area[m], law.stress,
                                        want_tangent=False)
        np.add.at(out, b, res.T_b)
        np.add.at(out, a, -res.T_b)
    return out


def _deformed(cell: UnitCell, lam: float, lam_z: float) -> np.ndarray:
    return cell.nodes * np.array([lam, lam, lam_z])


def _top_z_force(cell, lam, lam_z, materials):
    mat = materials.matrix
    ecm = mr_principal_stress(lam_z, lam, lam, mat.mu1_MPa, mat.mu2_MPa, mat.bulk_MPa) * cell.L_ip**2
    trusses = _truss_nodal_forces(cell, _deformed(cell, lam, lam_z), materials)[list(TOP), 2].sum()
    return ecm + trusses


def _thickness_stretch(cell, lam, materials, tol=1e-14):
    """lambda_z with zero net z-force on the top face (bisection: the force grows with lambda_z)."""
    lo, hi = 0.2, 3.0
    g_lo = _top_z_force(cell, lam, lo, materials)
    if g_lo > 0 or _top_z_force(cell, lam, hi, materials) < 0:
        raise RuntimeError(f"no free thickness found at stretch {lam}")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if _top_z_force(cell, lam, mid, materials) > 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def equibiaxial_response(f: float, stretches, materials: Materials = Materials(),
                         facet_area_mm2: float = 1.0, areas: str = "weighting",
                         thickness: str = "fixed") -> EquibiaxialResponse:
    """Lateral facet force of the odd unit cell of shape factor f at each in-plane stretch."""
    if thickness not in THICKNESS:
        raise ValueError(f"thickness must be one of {THICKNESS}")
    cell = make_unit_cell(f, facet_area_mm2, areas)
    mat = materials.matrix
    bd = cell.body_diagonal
    cols = {k: [] for k in ("lz", "ecm", "col", "xl", "bd", "bds")}
    xp = list(X_PLUS)
    for lam in np.atleast_1d(np.asarray(stretches, float)):
        lz = _thickness_stretch(cell, lam, materials) if thickness == "free" else 1.0
        x = _deformed(cell, lam, lz)
        cols["lz"].append(lz)
        cols["ecm"].append(mr_principal_stress(lam, lam, lz, mat.mu1_MPa, mat.mu2_MPa, mat.bulk_MPa)
                           * cell.facet_area)
        cols["col"].append(_truss_nodal_forces(cell, x, materials, cell.kind == COLLAGEN)[xp, 0].sum())
        cols["xl"].append(_truss_nodal_forces(cell, x, materials, (cell.kind != COLLAGEN) & ~bd)[xp, 0].sum())
        cols["bd"].append(_truss_nodal_forces(cell, x, materials, bd)[xp, 0].sum())
        d = x[cell.pairs[bd, 1]] - x[cell.pairs[bd, 0]]
        cols["bds"].append(np.linalg.norm(d[0]) / cell.length[bd][0])
    c = {k: np.array(v) for k, v in cols.items()}
    return EquibiaxialResponse(np.atleast_1d(np.asarray(stretches, float)), c["lz"],
                               c["ecm"] + c["col"] + c["xl"] + c["bd"], c["ecm"], c["col"], c["xl"],
                               c["bd"], c["bds"])
