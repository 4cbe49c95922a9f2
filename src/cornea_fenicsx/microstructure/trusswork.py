"""The trusswork: collagen fibrils and proteoglycan crosslinks built from odd/even unit cells
(paper §2.2, Fig. 2B-C; MODEL.md §3).

Unit cell of an odd layer, corners in VTK order (bottom = posterior face 0-3, top = anterior
face 4-7; i along 0->1, j along 0->3):
  bottom face: collagen along i, crosslinks along j, both face diagonals crosslinks;
  top face:    collagen along j, crosslinks along i, both face diagonals crosslinks;
  the 4 body diagonals: out-of-plane crosslinks.
An even layer is the mirror through the thickness, so node surface s carries collagen along i
when s is even and along j when s is odd: each surface is a lamina and successive laminae
alternate. Reading of "four diagonal out-of-plane crosslinks" taken here: the body diagonals
(BODY_DIAGONALS, the one place this choice lives).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.grid import StructuredGrid

COLLAGEN, CROSSLINK = 0, 1
EDGES_I = ((0, 1), (3, 2), (4, 5), (7, 6))
EDGES_J = ((0, 3), (1, 2), (4, 7), (5, 6))
FACE_DIAGONALS = ((0, 2), (1, 3), (4, 6), (5, 7))
BODY_DIAGONALS = ((0, 6), (1, 7), (2, 4), (3, 5))
CELL_PAIRS = np.array(EDGES_I + EDGES_J + FACE_DIAGONALS + BODY_DIAGONALS)  # (16, 2)
REFERENCE_AREA_MM2 = 1.0  # Ā of paper Eq. (Weight)


@dataclass(frozen=True)
class Trusswork:
    """All trusses of a grid, each once. Node indices refer to `grid.nodes`."""

    nodes: np.ndarray        # (t, 2) grid node indices (a, b)
    kind: np.ndarray         # (t,) COLLAGEN or CROSSLINK
    area_mm2: np.ndarray     # (t,) reference cross-section A = w_M w_L Ā (halved in symmetry planes)
    length_mm: np.ndarray    # (t,) reference length L = |X_b - X_a|
    owner_cell: np.ndarray   # (t,) grid cell whose unit cell evaluates the truss

    @property
    def counts(self) -> dict:
        collagen = int(np.count_nonzero(self.kind == COLLAGEN))
        return {"total": int(len(self.kind)), "collagen": collagen,
                "crosslink": int(len(self.kind)) - collagen}

    def midpoints(self, reference_nodes: np.ndarray) -> np.ndarray:
        return 0.5 * (reference_nodes[self.nodes[:, 0]] + reference_nodes[self.nodes[:, 1]])


def cell_truss_kinds(grid: StructuredGrid) -> np.ndarray:
    """(m, 16) kind of each of the 16 cell trusses, from the lamina direction of its surface."""
    bottom_s = grid.cell_ijk[:, 2] - 1                      # surface of the posterior face
    m = len(bottom_s)
    kinds = np.full((m, 16), CROSSLINK)
    surf_of_edge = np.stack([bottom_s, bottom_s, bottom_s + 1, bottom_s + 1], axis=1)  # (m, 4)
    kinds[:, 0:4] = np.where(surf_of_edge % 2 == 0, COLLAGEN, CROSSLINK)   # edges along i
    kinds[:, 4:8] = np.where(surf_of_edge % 2 == 1, COLLAGEN, CROSSLINK)   # edges along j
    return kinds


def build_trusswork(grid: StructuredGrid) -> Trusswork:
    n, nl = grid.params.n_meridian, grid.params.n_layers
    pairs = grid.hexes[:, CELL_PAIRS]                        # (m, 16, 2)
    kinds = cell_truss_kinds(grid)
    cells = np.repeat(np.arange(len(grid.hexes)), 16)
    a, b = pairs[..., 0].ravel(), pairs[..., 1].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * len(grid.nodes) + hi
    # one truss per distinct node pair; the first cell (in grid order) that contains it owns it
    _, first = np.unique(key, return_index=True)
    first = np.sort(first)
    nodes = np.stack([lo[first], hi[first]], axis=1)
    kind = kinds.ravel()[first]

    s = grid.node_ijs[:, 2]
    on_face = ((s[nodes[:, 0]] == 0) & (s[nodes[:, 1]] == 0)) | \
              ((s[nodes[:, 0]] == nl) & (s[nodes[:, 1]] == nl))
    w_layer = np.where(on_face, 1.0 / (2 * nl), 1.0 / nl)
    area = REFERENCE_AREA_MM2 * w_layer / n
    area = area * _symmetry_plane_factor(grid, nodes)
    length = np.linalg.norm(grid.nodes[nodes[:, 1]] - grid.nodes[nodes[:, 0]], axis=1)
    return Trusswork(nodes, kind, area, length, cells[first])


def _symmetry_plane_factor(grid: StructuredGrid, nodes: np.ndarray) -> np.ndarray:
    """1/2 for a truss lying in a symmetry plane of a reduced mesh (the other half is mirrored)."""
    n = grid.params.n_meridian
    ijs = grid.node_ijs
    factor = np.ones(len(nodes))
    planes = {"half": (0,), "quarter": (0, 1)}.get(grid.params.symmetry, ())
    for axis in planes:
        mid = 2 * ijs[:, axis] == n
        factor[mid[nodes[:, 0]] & mid[nodes[:, 1]]] *= 0.5
    return factor
