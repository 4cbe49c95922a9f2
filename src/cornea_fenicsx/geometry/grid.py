"""The structured cornea grid in pure numpy: nodes, hexahedra and boundary quads in grid order.

In plane, the square [-1, 1]² is mapped onto the limbus disk by transfinite (Coons)
interpolation of four 90° limbus arcs with equally spaced nodes — the same map as gmsh's
transfinite surface. Grid lines therefore run along NT (i) and SI (j) at the centre and turn
circumferential/radial towards the limbus, following the collagen architecture of the stroma
(Aghamohammadzadeh 2004). Through the thickness every in-plane point carries a column of
N_L + 1 equally spaced nodes along the inward anterior normal.

Indices: node (i, j, s) with i, j = 0..N_M and s = 0 (posterior) .. N_L (anterior); its flat
id in the full grid is i + (N_M+1) (j + (N_M+1) s). Cell (ci, cj, k) has layer k = 1..N_L
(k = 1 at the posterior side). Half (x >= 0) and quarter (x, y >= 0) grids keep the full
grid's indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..validation import is_integer, require, require_choice, require_integer, require_number
from .biconic import CorneaGeometry

SYMMETRIES = ("full", "half", "quarter", "auto")  # auto: resolved by the scene (workflows/scene.py, Scene.resolved_mesh)
RESOLUTIONS = ("manual", "auto")  # auto: N_M, N_L from the error model (analysis/resolution.py)


@dataclass(frozen=True)
class MeshParameters:
    """Discretisation: N_M elements along each principal meridian diameter, N_L layers (odd).

    resolution = "auto" (ecm-only and variance-based models only) replaces n_meridian and
    n_layers by the cheapest mesh whose predicted relative apex-displacement error is at most
    target_error (analysis/resolution.py). reference_nodes is checked with the scene
    (workflows/reference.py) and read by `reference_nodes.reference_grid`."""

    n_meridian: int = 26
    n_layers: int = 3
    symmetry: str = "auto"  # auto (the smallest part the scene allows) | full | half (x >= 0) | quarter (x, y >= 0)
    reference_nodes: str = ""  # .npz of node coordinates in grid order replacing the geometry's (reference.py)
    resolution: str = "manual"  # manual | auto
    target_error: float = 0.01  # relative apex-displacement error for resolution = "auto" (1 = 100 %)

    def __post_init__(self):
        for name in ("n_meridian", "n_layers"):
            value = getattr(self, name)
            require(is_integer(value), name, f"an integer is required (got {value!r})")
        require_integer(self.n_meridian, "n_meridian", f"must be an integer >= 2 (got {self.n_meridian})", 2)
        require(self.n_layers >= 1 and self.n_layers % 2 == 1, "n_layers", "must be an odd integer >= 1, "
                f"so that laminae of both directions are equally many (got {self.n_layers})")
        require_choice(self.symmetry, "symmetry", SYMMETRIES)
        if self.symmetry in ("half", "quarter") and self.n_meridian % 2:
            raise InputError("symmetry", f"'{self.symmetry}' needs an even n_meridian "
                             f"(got {self.n_meridian})")
        require_choice(self.resolution, "resolution", RESOLUTIONS)
        require_number(self.target_error, "target_error",
                       f"must be in [1e-4, 0.5] (relative error; got {self.target_error})", 1e-4, 0.5)
        require(isinstance(self.reference_nodes, str), "reference_nodes",
                f"must be a string (got {self.reference_nodes!r})")
        if self.reference_nodes and self.resolution == "auto":
            raise InputError("resolution", "'auto' cannot be combined with reference_nodes (the file fixes the mesh)")


def disk_map(u, v, radius):
    """Coons map of the square (u, v) in [-1, 1]² onto the disk of the given radius.

    The four sides go to four 90° arcs (corners at 45°); straight centre lines stay straight.
    """
    q = np.pi / 4
    x = radius * (u * np.cos(q * v) + np.sin(q * u) - u / np.sqrt(2))
    y = radius * (v * np.cos(q * u) + np.sin(q * v) - v / np.sqrt(2))
    return x, y


@dataclass(frozen=True)
class StructuredGrid:
    """Nodes, hexahedra and boundary quads of one cornea mesh, all in grid order."""

    params: MeshParameters
    nodes: np.ndarray          # (n, 3) reference coordinates, mm
    node_ijs: np.ndarray       # (n, 3) grid indices (i, j, s)
    hexes: np.ndarray          # (m, 8) node indices, VTK/gmsh corner order
    cell_ijk: np.ndarray       # (m, 3) (ci, cj, k), k = 1..N_L
    facets: dict               # name -> (f, 4) node indices of boundary quads

    @property
    def flat_ids(self) -> np.ndarray:
        n1 = self.params.n_meridian + 1
        i, j, s = self.node_ijs.T
        return i + n1 * (j + n1 * s)


def _index_ranges(params: MeshParameters):
    n = params.n_meridian
    lo_i = n // 2 if params.symmetry in ("half", "quarter") else 0
    lo_j = n // 2 if params.symmetry == "quarter" else 0
    return np.arange(lo_i, n + 1), np.arange(lo_j, n + 1)


def node_indices(params: MeshParameters) -> np.ndarray:
    """(i, j, s) of every node of the part `params` describes, in grid order (i fastest, then
    j, then s)."""
    irange, jrange = _index_ranges(params)
    s_idx, j_idx, i_idx = np.meshgrid(np.arange(params.n_layers + 1), jrange, irange, indexing="ij")
    return np.stack([i_idx.ravel(), j_idx.ravel(), s_idx.ravel()], axis=1)


def build_grid(geometry: CorneaGeometry, params: MeshParameters,
               nodes: np.ndarray | None = None) -> StructuredGrid:
    """The grid of `geometry`; `nodes` (grid order), if given, replace its node positions
    (a reference_nodes file: `reference_nodes.reference_grid`)."""
    if params.symmetry == "auto":
        raise ValueError("mesh symmetry 'auto' must be resolved by the scene before meshing")
    n, nl = params.n_meridian, params.n_layers
    irange, jrange = _index_ranges(params)
    ni, nj = len(irange), len(jrange)
    ijs = node_indices(params)

    u = -1.0 + 2.0 * ijs[:, 0] / n
    v = -1.0 + 2.0 * ijs[:, 1] / n
    x, y = disk_map(u, v, geometry.limbus_radius_mm)
    x[ijs[:, 0] * 2 == n] = 0.0  # exact symmetry planes
    y[ijs[:, 1] * 2 == n] = 0.0
    top = np.stack([x, y, geometry.anterior_z(x, y)], axis=1)
    depth = geometry.thickness_along_normal(x, y)
    inward = -geometry.anterior_normal(x, y)
    frac = 1.0 - ijs[:, 2] / nl  # s = N_L on the anterior surface
    computed = top + (frac * depth)[:, None] * inward
    computed[:, 0][ijs[:, 0] * 2 == n] = 0.0
    computed[:, 1][ijs[:, 1] * 2 == n] = 0.0
    if nodes is not None:  # the reference configuration given node by node
        nodes = np.array(nodes, dtype=float)
    elif params.reference_nodes:
        raise ValueError("params.reference_nodes is set: build the grid with reference_nodes.reference_grid")
    else:
        nodes = computed

    def node(a, b, s):  # local index of node with local in-plane offsets (a, b) and surface s
        return a + ni * (b + nj * s)

    ck, cb, ca = np.meshgrid(np.arange(nl), np.arange(nj - 1), np.arange(ni - 1), indexing="ij")
    ca, cb, ck = ca.ravel(), cb.ravel(), ck.ravel()
    hexes = np.stack([node(ca, cb, ck), node(ca + 1, cb, ck), node(ca + 1, cb + 1, ck),
                      node(ca, cb + 1, ck), node(ca, cb, ck + 1), node(ca + 1, cb, ck + 1),
                      node(ca + 1, cb + 1, ck + 1), node(ca, cb + 1, ck + 1)], axis=1)
    cell_ijk = np.stack([irange[ca], jrange[cb], ck + 1], axis=1)

    facets = _boundary_quads(ni, nj, nl, node, params)
    return StructuredGrid(params, nodes, ijs.astype(np.int64), hexes.astype(np.int64),
                          cell_ijk.astype(np.int64), facets)


def _boundary_quads(ni, nj, nl, node, params):
    a, b = np.meshgrid(np.arange(ni - 1), np.arange(nj - 1), indexing="ij")
    a, b = a.ravel(), b.ravel()

    def surface(s):
        return np.stack([node(a, b, s), node(a + 1, b, s), node(a + 1, b + 1, s), node(a, b + 1, s)], 1)

    def side_i(a0):  # quads at fixed local i offset a0, spanning j and s
        bb, ss = np.meshgrid(np.arange(nj - 1), np.arange(nl), indexing="ij")
        bb, ss = bb.ravel(), ss.ravel()
        return np.stack([node(a0, bb, ss), node(a0, bb + 1, ss), node(a0, bb + 1, ss + 1), node(a0, bb, ss + 1)], 1)

    def side_j(b0):
        aa, ss = np.meshgrid(np.arange(ni - 1), np.arange(nl), indexing="ij")
        aa, ss = aa.ravel(), ss.ravel()
        return np.stack([node(aa, b0, ss), node(aa + 1, b0, ss), node(aa + 1, b0, ss + 1), node(aa, b0, ss + 1)], 1)

    sym = params.symmetry
    limbus = [side_i(ni - 1), side_j(nj - 1)]
    if sym == "full":
        limbus.append(side_i(0))
    if sym in ("full", "half"):
        limbus.append(side_j(0))
    facets = {"posterior": surface(0), "anterior": surface(nl), "limbus": np.concatenate(limbus)}
    if sym in ("half", "quarter"):
        facets["symmetry_x"] = side_i(0)
    if sym == "quarter":
        facets["symmetry_y"] = side_j(0)
    return facets


def corner_scaled_jacobians(nodes: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """Scaled Jacobian (det of the three unit edge vectors) at each of the 8 corners, (m, 8)."""
    # for each VTK corner: the three neighbours along local +i/-i, +j/-j, +s/-s, in right-handed order
    nbrs = np.array([[1, 3, 4], [2, 0, 5], [3, 1, 6], [0, 2, 7],
                     [7, 5, 0], [4, 6, 1], [5, 7, 2], [6, 4, 3]])
    x = nodes[hexes]                                   # (m, 8, 3)
    e = x[:, nbrs, :] - x[:, :, None, :]               # (m, 8, 3, 3)
    e /= np.linalg.norm(e, axis=-1, keepdims=True)
    return np.linalg.det(e)


# cells a time for the grid's quality numbers: the corners' edge vectors and their determinant's
# copy are ~300 B a cell each (at 1M dofs, whole, ~0.4 GB at once, the run's late peak)
_QUALITY_CHUNK = 1 << 14


def min_scaled_jacobian(nodes: np.ndarray, hexes: np.ndarray) -> float:
    """The least of `corner_scaled_jacobians` (NaN if one is), a chunk of cells at a time."""
    return float(np.min([corner_scaled_jacobians(nodes, hexes[k:k + _QUALITY_CHUNK]).min()
                         for k in range(0, len(hexes), _QUALITY_CHUNK)]))


def mean_shape_factor(nodes: np.ndarray, hexes: np.ndarray) -> float:
    """The mean of `shape_factors`, computed a chunk of cells at a time."""
    total = sum(float(shape_factors(nodes, hexes[k:k + _QUALITY_CHUNK]).sum())
                for k in range(0, len(hexes), _QUALITY_CHUNK))
    return total / len(hexes)


def shape_factors(nodes: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """Per-cell shape factor f = L_IP / L_OP (paper §3.2): mean in-plane edge length over the
    mean through-thickness edge length."""
    x = nodes[hexes]
    in_plane = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4)]
    through = [(0, 4), (1, 5), (2, 6), (3, 7)]

    def mean_len(pairs):
        return np.mean([np.linalg.norm(x[:, b] - x[:, a], axis=1) for a, b in pairs], axis=0)

    return mean_len(in_plane) / mean_len(through)
